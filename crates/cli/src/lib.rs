//! The `sandvib` command line as a library: argument types, terminal output and file IO
//! around `sandvib_pipeline`, which holds every domain rule. The binary (`main.rs`) is the
//! clap front end over these.

pub mod check_cmd;
pub mod commands;
pub mod files;
pub mod history_cmd;
pub mod inspect;
pub mod terminal;
