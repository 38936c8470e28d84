//! The recording's metadata and attachments written during a run: the plant's effective
//! configuration as it arrives on `plant_config` (docs/design.md, "Recording format").
use std::collections::BTreeMap;
use std::io::{Seek, Write};

use mcap::records::Metadata;
use mcap::Attachment;

use super::writer::RecordWriter;
use super::RecordError;
use crate::plant_config::PlantConfigText;

impl<W: Write + Seek> RecordWriter<W> {
    /// Writes the plant's effective configuration, as the plant published it on
    /// `plant_config`: the `levsim.plant` metadata (engine, mode, duration, initial
    /// condition) and the plant TOML as the `plant-config.toml` attachment, unless one was
    /// attached at the start. Only the first call writes; returns whether it did.
    pub fn write_plant_config(&mut self, c: &PlantConfigText) -> Result<bool, RecordError> {
        if self.plant_config_written {
            return Ok(false);
        }
        let err = |source| RecordError::Mcap {
            path: self.path.clone(),
            source,
        };
        let mut m = BTreeMap::new();
        m.insert("engine".to_string(), c.engine.clone());
        m.insert("lockstep".into(), c.lockstep.to_string());
        if let Some(d) = c.duration_s {
            m.insert("duration_s".into(), d.to_string());
        }
        m.insert("initial".into(), c.initial.clone());
        m.insert("plant_toml_included".into(), c.toml.is_some().to_string());
        self.mcap
            .write_metadata(&Metadata {
                name: super::META_PLANT.into(),
                metadata: m,
            })
            .map_err(err)?;
        let name = super::ATTACH_PLANT_CONFIG;
        if let Some(toml) = c
            .toml
            .as_ref()
            .filter(|_| !self.attached.iter().any(|a| a == name))
        {
            self.mcap
                .attach(&Attachment {
                    log_time: self.zeta_times.latest_t_ns(),
                    create_time: super::unix_now_ns() as u64,
                    name: name.into(),
                    media_type: "application/toml".into(),
                    data: std::borrow::Cow::Borrowed(toml.as_bytes()),
                })
                .map_err(err)?;
            self.attached.push(name.into());
        }
        self.plant_config_written = true;
        Ok(true)
    }
}
