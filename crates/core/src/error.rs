//! Typed errors of the core library. The binary wraps them with `anyhow`.

use thiserror::Error;

/// Everything that can go wrong in the core, from a case file to a diverging run.
#[derive(Debug, Error)]
pub enum PanelError {
    /// A case field (or a `--set` override) holds a value that is not allowed.
    #[error("invalid case field `{key}` = {value}: {allowed}")]
    InvalidField {
        key: String,
        value: String,
        allowed: String,
    },

    /// An override or case document names a key the case does not have.
    #[error("unknown case key `{key}`; known keys are: {known}")]
    UnknownKey { key: String, known: String },

    /// The case document is not valid TOML or does not match the case schema.
    #[error("case document: {0}")]
    CaseSyntax(String),

    /// A numerical step could not be carried out (factorisation, eigen-solution, Riccati).
    #[error("numerical failure in {stage}: {reason}")]
    Numerical { stage: &'static str, reason: String },

    /// The finite-element model does not have what an analysis needs.
    #[error("model: {0}")]
    Model(String),

    /// A time integration left the physical range and was stopped.
    #[error("simulation diverged at tau = {tau:.4} (t = {time_s:.6} s, step {step}): {reason}")]
    Diverged {
        tau: f64,
        time_s: f64,
        step: u64,
        reason: String,
    },

    /// The files of a sharded study do not fit together (`study`): which file, which shard.
    #[error("study: {0}")]
    Study(String),

    /// A case given beside a model built from another one (a front end that did not rebuild,
    /// or an internal misuse): which section of the case differs.
    #[error("the case does not describe the built model: its `{section}` differs (rebuild the model from the case)")]
    ModelMismatch { section: &'static str },

    /// A background study was stopped by its user.
    #[error("cancelled")]
    Cancelled,

    /// Writing an export failed; the target file was not created or replaced.
    #[error("cannot write `{path}`: {source}")]
    Io {
        path: String,
        #[source]
        source: std::io::Error,
    },
}

pub type Result<T> = std::result::Result<T, PanelError>;

impl PanelError {
    pub(crate) fn field(
        key: &str,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        PanelError::InvalidField {
            key: key.to_string(),
            value: value.to_string(),
            allowed: allowed.into(),
        }
    }

    pub(crate) fn numerical(stage: &'static str, reason: impl Into<String>) -> Self {
        PanelError::Numerical {
            stage,
            reason: reason.into(),
        }
    }
}
