//! The plant's effective configuration as a payload: what a recording needs to be
//! resimulated (engine, mode, initial condition, the plant TOML with every default filled
//! in). The plant publishes it once on `plant_config`, a service with history, so a
//! recorder or viewer started at any time — by the launcher or by hand — receives it
//! (docs/design.md, "Services").
#[cfg(feature = "zero-copy")]
use iceoryx2::prelude::ZeroCopySend;

/// Room for the plant TOML (bytes). A default configuration takes about 3 KiB; a long
/// fault schedule more.
pub const PLANT_TOML_MAX: usize = 64 * 1024;
/// Room for the engine name and for the initial-condition text (bytes).
pub const SHORT_TEXT_MAX: usize = 256;

/// `plant_config`: the effective configuration of the running plant.
#[derive(Debug, Clone, Copy)]
#[cfg_attr(feature = "zero-copy", derive(ZeroCopySend), type_name("PlantConfig"))]
#[repr(C)]
pub struct PlantConfig {
    /// 1 in lockstep, 0 in real time.
    pub lockstep: u32,
    /// 1 if `toml` holds the whole plant TOML, 0 if it did not fit (then it is empty).
    pub toml_complete: u32,
    /// Run length in simulated seconds; NaN until stopped.
    pub duration_s: f64,
    pub engine_len: u32,
    pub initial_len: u32,
    pub toml_len: u32,
    /// `sampled`, `averaged` or `carrier` (UTF-8, `engine_len` bytes).
    pub engine: [u8; SHORT_TEXT_MAX],
    /// The initial condition as `--initial` takes it (UTF-8, `initial_len` bytes).
    pub initial: [u8; SHORT_TEXT_MAX],
    /// The plant TOML (UTF-8, `toml_len` bytes).
    pub toml: [u8; PLANT_TOML_MAX],
}

/// The fields of a [`PlantConfig`] as text.
#[derive(Debug, Clone, PartialEq)]
pub struct PlantConfigText {
    pub engine: String,
    pub lockstep: bool,
    pub duration_s: Option<f64>,
    pub initial: String,
    /// `None` if the TOML did not fit in the payload.
    pub toml: Option<String>,
}

/// Why a [`PlantConfigText`] does not fit in a [`PlantConfig`]: a text over
/// [`SHORT_TEXT_MAX`] bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum PlantConfigError {
    #[error("engine name over {SHORT_TEXT_MAX} bytes")]
    EngineTooLong,
    #[error("initial condition over {SHORT_TEXT_MAX} bytes")]
    InitialTooLong,
}

/// Why a received [`PlantConfig`] is malformed (a foreign publisher): which text field, and
/// what is wrong with it.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("{field}: {problem}")]
pub struct MalformedPlantConfig {
    /// `engine`, `initial` or `toml`.
    pub field: &'static str,
    #[source]
    pub problem: TextProblem,
}

/// What is wrong with one text field of a [`PlantConfig`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum TextProblem {
    /// Its length field says more bytes than the field has.
    #[error("length {len} exceeds the field's {room} bytes")]
    Length { len: u32, room: usize },
    #[error("not UTF-8: {0}")]
    Utf8(#[source] std::string::FromUtf8Error),
}

fn put(dst: &mut [u8], text: &str) -> Option<u32> {
    let b = text.as_bytes();
    (b.len() <= dst.len()).then(|| {
        dst[..b.len()].copy_from_slice(b);
        b.len() as u32
    })
}

/// The text of the field `field` (`src`, of which `len` bytes are used).
fn get(field: &'static str, src: &[u8], len: u32) -> Result<String, MalformedPlantConfig> {
    let malformed = |problem| MalformedPlantConfig { field, problem };
    let b = src.get(..len as usize).ok_or_else(|| {
        malformed(TextProblem::Length {
            len,
            room: src.len(),
        })
    })?;
    String::from_utf8(b.to_vec()).map_err(|e| malformed(TextProblem::Utf8(e)))
}

impl PlantConfig {
    /// The payload for `text` (boxed: it is 64 KiB). A TOML longer than [`PLANT_TOML_MAX`]
    /// is left out (`toml_complete = 0`); an engine or initial text too long is an error.
    pub fn new(text: &PlantConfigText) -> Result<Box<PlantConfig>, PlantConfigError> {
        let mut p = Box::new(PlantConfig {
            lockstep: u32::from(text.lockstep),
            toml_complete: 0,
            duration_s: text.duration_s.unwrap_or(f64::NAN),
            engine_len: 0,
            initial_len: 0,
            toml_len: 0,
            engine: [0; SHORT_TEXT_MAX],
            initial: [0; SHORT_TEXT_MAX],
            toml: [0; PLANT_TOML_MAX],
        });
        p.engine_len = put(&mut p.engine, &text.engine).ok_or(PlantConfigError::EngineTooLong)?;
        p.initial_len =
            put(&mut p.initial, &text.initial).ok_or(PlantConfigError::InitialTooLong)?;
        if let Some(toml) = &text.toml {
            if let Some(n) = put(&mut p.toml, toml) {
                p.toml_len = n;
                p.toml_complete = 1;
            }
        }
        Ok(p)
    }

    /// The text fields back, or why the payload is malformed (a foreign publisher).
    pub fn text(&self) -> Result<PlantConfigText, MalformedPlantConfig> {
        Ok(PlantConfigText {
            engine: get("engine", &self.engine, self.engine_len)?,
            lockstep: self.lockstep != 0,
            duration_s: self.duration_s.is_finite().then_some(self.duration_s),
            initial: get("initial", &self.initial, self.initial_len)?,
            toml: if self.toml_complete != 0 {
                Some(get("toml", &self.toml, self.toml_len)?)
            } else {
                None
            },
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn text(toml: Option<String>) -> PlantConfigText {
        PlantConfigText {
            engine: "carrier".into(),
            lockstep: true,
            duration_s: Some(0.5),
            initial: "z=2e-6".into(),
            toml,
        }
    }

    #[test]
    fn round_trips_and_leaves_out_a_toml_that_does_not_fit() {
        let t = text(Some("[geometry]\ngap_m = 1.34e-4\n".into()));
        assert_eq!(PlantConfig::new(&t).unwrap().text().unwrap(), t);
        let big = text(Some("#".repeat(PLANT_TOML_MAX + 1)));
        let p = PlantConfig::new(&big).unwrap();
        assert_eq!(p.toml_complete, 0);
        assert_eq!(p.text().unwrap().toml, None);
        let mut none = text(None);
        none.duration_s = None;
        assert_eq!(PlantConfig::new(&none).unwrap().text().unwrap(), none);
    }

    #[test]
    fn a_malformed_payload_is_an_error_not_a_panic() {
        let mut p = PlantConfig::new(&text(None)).unwrap();
        p.initial_len = u32::MAX;
        let e = p.text().unwrap_err();
        assert_eq!(e.field, "initial");
        assert!(matches!(e.problem, TextProblem::Length { .. }), "{e}");
        assert!(e.to_string().starts_with("initial: length"), "{e}");
        p.initial_len = 2;
        p.initial[0] = 0xff;
        let e = p.text().unwrap_err();
        assert!(matches!(e.problem, TextProblem::Utf8(_)), "{e}");
        assert!(e.to_string().contains("UTF-8"), "{e}");
    }

    #[test]
    fn a_text_too_long_is_refused_by_name() {
        let mut t = text(None);
        t.initial = "z".repeat(SHORT_TEXT_MAX + 1);
        assert_eq!(
            PlantConfig::new(&t).unwrap_err(),
            PlantConfigError::InitialTooLong
        );
        t.engine = "e".repeat(SHORT_TEXT_MAX + 1);
        assert_eq!(
            PlantConfig::new(&t).unwrap_err(),
            PlantConfigError::EngineTooLong
        );
    }
}
