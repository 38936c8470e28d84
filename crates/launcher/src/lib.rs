//! `levsim run` and `levsim bench`: the launcher that starts plant, controller and recorder
//! as separate processes and supervises them ([`launcher`], its children [`children`] and
//! their configuration files [`config_files`]), the run's summary ([`run_summary`]) and its
//! verdict ([`verdict`]), and the real-time bench ([`bench`]).
//!
//! May use: levsim-model, levsim-engine, levsim-control, levsim-faults, levsim-record,
//! levsim-sim, levsim-rt, levsim-ipc, levsim-runtime. It is its own crate so an edit here
//! rebuilds neither the process loops nor the bridge.
pub mod bench;
pub mod children;
pub mod config_files;
pub mod launcher;
pub mod run_summary;
pub use levsim_runtime::verdict;

/// Why `levsim run` or `levsim bench` could not run, or how a run failed: one line, with
/// its source kept.
#[derive(Debug, thiserror::Error)]
pub enum LaunchError {
    #[error(transparent)]
    Params(#[from] levsim_model::params::ParamError),
    #[error(transparent)]
    Controller(#[from] levsim_control::config::ConfigError),
    #[error(transparent)]
    Law(#[from] levsim_control::state_space::StateSpaceError),
    #[error(transparent)]
    Ipc(#[from] levsim_ipc::services::IpcError),
    #[error(transparent)]
    Record(#[from] levsim_record::RecordError),
    #[error("cannot write the effective configuration: {0}")]
    Toml(#[from] toml::ser::Error),
    #[error("{what}: {source}")]
    Io {
        what: String,
        source: std::io::Error,
    },
    #[error("{what}: {source}")]
    Json {
        what: &'static str,
        source: serde_json::Error,
    },
    #[error("another recorder holds this instance's progress service: {0}")]
    ProgressTaken(levsim_ipc::services::IpcError),
    /// An option the run cannot start with, said before any process starts.
    #[error("{0}")]
    Invalid(String),
    /// A child failed: its one-line failure.
    #[error("{0}")]
    Failed(String),
    #[error("levitation lost at t = {t_s:.4} s: {cause} (--allow-loss to carry on)")]
    LevitationLost { t_s: f64, cause: String },
    #[error("{0} panicked")]
    Panicked(&'static str),
}

/// `io::Result` with what was being done, as a [`LaunchError`].
pub(crate) trait Doing<T> {
    fn doing(self, what: impl Into<String>) -> Result<T, LaunchError>;
}

impl<T> Doing<T> for std::io::Result<T> {
    fn doing(self, what: impl Into<String>) -> Result<T, LaunchError> {
        self.map_err(|source| LaunchError::Io {
            what: what.into(),
            source,
        })
    }
}
