//! Wall-clock instants as ns since the Unix epoch and as ISO 8601 UTC text
//! (`2026-06-02T09:00:00Z`), for the logs' start time in `summary.json` and the generator's
//! plan. Civil dates by Howard Hinnant's days-from-civil algorithm (proleptic Gregorian), so
//! no time-zone database and no date crate is needed for the one format we write.

const NS_PER_S: i64 = 1_000_000_000;
const S_PER_DAY: i64 = 86_400;

/// Days since 1970-01-01 of a civil date.
fn days_from_civil(y: i64, m: i64, d: i64) -> i64 {
    let y = if m <= 2 { y - 1 } else { y };
    let era = y.div_euclid(400);
    let yoe = y - era * 400;
    let mp = (m + 9) % 12;
    let doy = (153 * mp + 2) / 5 + d - 1;
    let doe = yoe * 365 + yoe / 4 - yoe / 100 + doy;
    era * 146_097 + doe - 719_468
}

/// The civil date (year, month, day) of a day count since 1970-01-01.
fn civil_from_days(z: i64) -> (i64, i64, i64) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    (yoe + era * 400 + i64::from(m <= 2), m, d)
}

/// `ns` since the epoch as `YYYY-MM-DDTHH:MM:SS.mmmZ` (milliseconds, truncated).
pub fn format(ns: i64) -> String {
    let s = ns.div_euclid(NS_PER_S);
    let ms = ns.rem_euclid(NS_PER_S) / 1_000_000;
    let (y, m, d) = civil_from_days(s.div_euclid(S_PER_DAY));
    let sod = s.rem_euclid(S_PER_DAY);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{ms:03}Z",
        sod / 3600,
        sod / 60 % 60,
        sod % 60
    )
}

/// Parses `YYYY-MM-DDTHH:MM:SS[.fff]Z` (UTC only) into ns since the epoch. The message
/// of an `Err` says what part is wrong.
pub fn parse(text: &str) -> Result<i64, String> {
    let bad = |why: &str| format!("`{text}` is not a UTC time YYYY-MM-DDTHH:MM:SSZ: {why}");
    let body = text
        .strip_suffix('Z')
        .ok_or_else(|| bad("it must end in Z (UTC)"))?;
    let (date, time) = body
        .split_once('T')
        .ok_or_else(|| bad("no T between date and time"))?;
    let num = |s: &str, what: &str| -> Result<i64, String> {
        if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
            return Err(bad(&format!("the {what} `{s}` is not a number")));
        }
        s.parse::<i64>()
            .map_err(|_| bad(&format!("the {what} `{s}` is too large")))
    };
    let dp: Vec<&str> = date.split('-').collect();
    let [y, mo, d] = dp[..] else {
        return Err(bad("the date is not YYYY-MM-DD"));
    };
    let (y, mo, d) = (num(y, "year")?, num(mo, "month")?, num(d, "day")?);
    let (hms, frac) = time.split_once('.').unwrap_or((time, ""));
    let tp: Vec<&str> = hms.split(':').collect();
    let [h, mi, s] = tp[..] else {
        return Err(bad("the time is not HH:MM:SS"));
    };
    let (h, mi, s) = (num(h, "hour")?, num(mi, "minute")?, num(s, "second")?);
    if !(1..=12).contains(&mo) {
        return Err(bad("the month must be 1 to 12"));
    }
    let month_days =
        days_from_civil(y + i64::from(mo == 12), mo % 12 + 1, 1) - days_from_civil(y, mo, 1);
    if d < 1 || d > month_days {
        return Err(bad(&format!(
            "day {d} is not in that month ({month_days} days)"
        )));
    }
    if h > 23 || mi > 59 || s > 59 {
        return Err(bad("hour, minute or second out of range"));
    }
    let frac_ns = if frac.is_empty() {
        0
    } else {
        if frac.len() > 9 {
            return Err(bad("more than 9 fractional digits"));
        }
        num(frac, "fraction")? * 10i64.pow(9 - frac.len() as u32)
    };
    let secs = days_from_civil(y, mo, d) * S_PER_DAY + h * 3600 + mi * 60 + s;
    secs.checked_mul(NS_PER_S)
        .and_then(|v| v.checked_add(frac_ns))
        .ok_or_else(|| bad("out of range for ns since 1970"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn known_instants() {
        // The generator's base time, 2025-12-06T05:46:40Z (checked with `date -u -d @1765000000`).
        assert_eq!(
            format(1_765_000_000_000_000_000),
            "2025-12-06T05:46:40.000Z"
        );
        assert_eq!(format(0), "1970-01-01T00:00:00.000Z");
        assert_eq!(parse("2025-12-06T05:46:40Z"), Ok(1_765_000_000_000_000_000));
        assert_eq!(
            parse("2024-02-29T23:59:59.5Z"),
            Ok(1_709_251_199_500_000_000)
        );
    }

    #[test]
    fn round_trip_over_leap_years_and_month_ends() {
        for ns in [
            0i64,
            951_782_400_123_000_000,
            4_107_542_399_999_000_000,
            -86_400_000_000_000,
        ] {
            assert_eq!(parse(&format(ns)), Ok(ns), "{}", format(ns));
        }
    }

    #[test]
    fn malformed_times_are_refused_with_the_reason() {
        for (text, why) in [
            ("2026-06-02T09:00:00", "end in Z"),
            ("2026-06-02 09:00:00Z", "no T"),
            ("2026-13-02T09:00:00Z", "month"),
            ("2026-02-29T09:00:00Z", "day 29"),
            ("2026-06-02T24:00:00Z", "out of range"),
            ("2026-06-xxT09:00:00Z", "day `xx`"),
        ] {
            let e = parse(text).unwrap_err();
            assert!(e.contains(why) && e.contains(text), "{text}: {e}");
        }
    }
}
