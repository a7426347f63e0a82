//! The one error type of the ingest crate.

/// Everything that can go wrong reading and aligning a log. Every variant names the file,
/// and where it applies the channel (canonical signal), topic, field or column, and what
/// was found.
#[derive(Debug, thiserror::Error)]
pub enum IngestError {
    #[error("{file}: cannot read: {source}")]
    Io {
        file: String,
        #[source]
        source: std::io::Error,
    },

    #[error("{file}: not a valid MCAP file: {message}")]
    Mcap { file: String, message: String },

    #[error("{file}: not a valid MDF 4 file: {message}")]
    Mdf { file: String, message: String },
    #[error("{file}: not a valid CSV file: {message}")]
    Csv { file: String, message: String },

    #[error("{file}: channel `{channel}`: {message}")]
    Channel {
        file: String,
        channel: String,
        message: String,
    },

    #[error(
        "{file}: channel `{channel}`: cannot decode message on topic `{topic}` ({encoding}): {message}"
    )]
    Decode {
        file: String,
        channel: String,
        topic: String,
        encoding: String,
        message: String,
    },

    #[error("channel map `{map}`: {message}")]
    Config { map: String, message: String },

    #[error("{file}: run: {message}")]
    Run { file: String, message: String },

    #[error("{file}: polars: {message}")]
    Polars { file: String, message: String },
}

pub type Result<T, E = IngestError> = std::result::Result<T, E>;
