//! The configuration files `levsim run` hands to its children: the user's, or the
//! effective values written into a fresh private directory.
use super::launcher::RunOptions;
use crate::{Doing, LaunchError};
use levsim_control::config::ControllerConfig;
use levsim_model::params::Params;
use std::io::Write;
use std::path::PathBuf;

/// The config files handed to the children: the user's, or the effective values written
/// into a private temporary directory (mode 0700, created with a random name and removed
/// when dropped), so no other user can plant or read them. Its name carries the launcher's
/// pid, `levsim-run-<pid>-…`, so a directory left by a launcher that was killed (no drop)
/// is recognized and removed by the next one ([`remove_stale_dirs`]).
pub struct ConfigFiles {
    _dir: tempfile::TempDir,
    pub plant: PathBuf,
    pub controller: PathBuf,
    /// The controller's model setup, kept for its restart after a kill (a warm start).
    pub setup_cache: PathBuf,
}

const PREFIX: &str = "levsim-run-";

/// Removes the `levsim-run-<pid>-…` directories in `tmp` that belong to this user and whose
/// launcher is gone; returns how many. A directory that cannot be read or removed is left.
pub fn remove_stale_dirs(tmp: &std::path::Path) -> usize {
    use std::os::unix::fs::MetadataExt;
    // SAFETY: getuid has no preconditions.
    let uid = unsafe { libc::getuid() };
    let Ok(entries) = std::fs::read_dir(tmp) else {
        return 0;
    };
    let mut removed = 0;
    for e in entries.flatten() {
        let name = e.file_name();
        let Some(pid) = name
            .to_str()
            .and_then(|n| n.strip_prefix(PREFIX))
            .and_then(|rest| rest.split('-').next())
            .and_then(|p| p.parse::<u32>().ok())
        else {
            continue;
        };
        // a directory of ours (not a symlink), whose launcher no longer runs
        let ours = std::fs::symlink_metadata(e.path()).is_ok_and(|m| m.is_dir() && m.uid() == uid);
        let alive = std::path::Path::new(&format!("/proc/{pid}")).exists();
        if ours && !alive && std::fs::remove_dir_all(e.path()).is_ok() {
            removed += 1;
        }
    }
    removed
}

impl ConfigFiles {
    pub fn new(
        opts: &RunOptions,
        params: &Params,
        ctrl: &ControllerConfig,
    ) -> Result<Self, LaunchError> {
        // a private directory for the effective configurations and the controller's setup
        // cache
        use std::os::unix::fs::PermissionsExt;
        remove_stale_dirs(&std::env::temp_dir());
        let dir = tempfile::Builder::new()
            .prefix(&format!("{PREFIX}{}-", std::process::id()))
            .permissions(std::fs::Permissions::from_mode(0o700))
            .tempdir()
            .doing("cannot create a private temporary directory")?;
        let place =
            |given: &Option<PathBuf>, text: String, name: &str| -> Result<PathBuf, LaunchError> {
                if let Some(p) = given {
                    return Ok(p.clone());
                }
                let path = dir.path().join(name);
                let mut f = std::fs::OpenOptions::new()
                    .write(true)
                    .create_new(true)
                    .open(&path)
                    .doing(format!("cannot create {}", path.display()))?;
                f.write_all(text.as_bytes())
                    .doing(format!("cannot write {}", path.display()))?;
                Ok(path)
            };
        let plant = place(&opts.plant_config, toml::to_string(params)?, "plant.toml")?;
        let controller = place(
            &opts.controller_config,
            toml::to_string(ctrl)?,
            "controller.toml",
        )?;
        let setup_cache = dir.path().join("controller-setup.json");
        Ok(Self {
            _dir: dir,
            plant,
            controller,
            setup_cache,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use levsim_engine::EngineKind;
    use std::os::unix::fs::PermissionsExt;

    #[test]
    fn effective_configs_go_to_a_private_directory_with_a_random_name() {
        let opts = RunOptions {
            instance: "x".into(),
            engine: EngineKind::Sampled,
            lockstep: true,
            duration_s: Some(1.0),
            record: None,
            plant_config: None,
            controller_config: None,
            initial: String::new(),
            plant_args: vec![],
            live: false,
            recorder_args: vec![],
            encoding: levsim_record::Encoding::default(),
            live_view: None,
            live_rate_hz: 250.0,
            allow_loss: false,
            skip_machine_check: true,
            limits: crate::verdict::Limits::default(),
        };
        let (p, c) = (Params::default(), ControllerConfig::default());
        let a = ConfigFiles::new(&opts, &p, &c).unwrap();
        let b = ConfigFiles::new(&opts, &p, &c).unwrap();
        let dir = a.plant.parent().unwrap();
        assert_ne!(dir, b.plant.parent().unwrap(), "a new directory each run");
        let mode = std::fs::metadata(dir).unwrap().permissions().mode() & 0o777;
        assert_eq!(mode, 0o700, "only the user can enter it");
        assert_eq!(Params::load(Some(&a.plant)).unwrap(), p);
        let gone = dir.to_path_buf();
        drop(a);
        assert!(!gone.exists(), "removed with the run");
    }
}
