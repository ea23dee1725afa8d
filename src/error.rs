//! Why a bake did not produce output, and the exit code each reason gives.

use std::path::PathBuf;

/// Why a bake did not produce output.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// The input file cannot be used.
    #[error("{}: {message}", path.display())]
    Input {
        /// The input file.
        path: PathBuf,
        /// What is wrong with it.
        message: String,
    },
    /// The scene is valid but there is nothing to bake (no light, no surfaces).
    #[error("{}: {message}", path.display())]
    NothingToBake {
        /// The input file.
        path: PathBuf,
        /// Why.
        message: String,
    },
    /// The output could not be written.
    #[error("{}: {message}", path.display())]
    Output {
        /// The output folder.
        path: PathBuf,
        /// What failed.
        message: String,
    },
}

impl Error {
    /// The process exit code for this error (documented in the README).
    pub fn exit_code(&self) -> i32 {
        match self {
            Error::Input { .. } => 1,
            Error::NothingToBake { .. } => 3,
            Error::Output { .. } => 4,
        }
    }
}
