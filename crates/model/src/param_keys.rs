//! A continuous plant parameter named by its TOML key (`electrodes.gap_m`,
//! `realism.mismatch.u_gain[2]`): read it from, and write it into, a [`Params`]. What a fit
//! of the model to measurements varies (`levsim calibrate`, docs/calibration.md).
use super::params::{ParamError, Params};
use super::ranges::{range_of, Range};

/// A TOML key with an optional array index: `section.field` or `section.field[i]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ParamKey {
    /// The dotted path of tables and the field.
    pub path: Vec<String>,
    pub index: Option<usize>,
}

/// Why a key does not name a continuous parameter.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum KeyError {
    #[error("`{0}` is not a parameter key (write section.field or section.field[i])")]
    Syntax(String),
    #[error("`{0}` is not a key of the plant TOML")]
    Unknown(String),
    #[error("`{key}` is {what}, not a continuous parameter")]
    NotContinuous { key: String, what: &'static str },
    #[error("`{key}` has {len} entries: index {index} is out of range")]
    Index {
        key: String,
        index: usize,
        len: usize,
    },
    #[error("`{0}` follows from [layout]: vary a layout key (docs/design-space.md)")]
    Derived(String),
    #[error("the parameters cannot be written as TOML: {0}")]
    Serialize(String),
}

impl std::fmt::Display for ParamKey {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}", self.path.join("."))?;
        if let Some(i) = self.index {
            write!(f, "[{i}]")?;
        }
        Ok(())
    }
}

impl ParamKey {
    /// Parse `section.field` or `section.field[i]`.
    pub fn parse(text: &str) -> Result<Self, KeyError> {
        let bad = || KeyError::Syntax(text.to_string());
        let t = text.trim();
        let (dotted, index) = match t.split_once('[') {
            Some((d, rest)) => {
                let i = rest.strip_suffix(']').ok_or_else(bad)?;
                (d, Some(i.parse::<usize>().map_err(|_| bad())?))
            }
            None => (t, None),
        };
        let path: Vec<String> = dotted.split('.').map(str::to_string).collect();
        let ident = |p: &String| {
            !p.is_empty()
                && p.chars()
                    .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '_')
        };
        if path.len() < 2 || !path.iter().all(ident) {
            return Err(bad());
        }
        Ok(ParamKey { path, index })
    }

    /// The key's valid range, as [`Params::validate`] checks it (`None`: not bounded there).
    pub fn range(&self) -> Option<Range> {
        range_of(&self.path.join("."))
    }

    /// The keys this one stands for in `params`: itself, or every entry of an array
    /// (`realism.mismatch.u_gain` is `u_gain[0]` … `u_gain[3]`).
    pub fn expand(&self, params: &Params) -> Result<Vec<ParamKey>, KeyError> {
        match (self.index, self.lookup(&tree(params)?)?) {
            (None, toml::Value::Array(a)) => Ok((0..a.len())
                .map(|i| ParamKey {
                    path: self.path.clone(),
                    index: Some(i),
                })
                .collect()),
            _ => {
                self.value_in(params)?;
                Ok(vec![self.clone()])
            }
        }
    }

    fn lookup<'a>(&self, root: &'a toml::Value) -> Result<&'a toml::Value, KeyError> {
        let mut v = root;
        for p in &self.path {
            v = v
                .get(p.as_str())
                .ok_or_else(|| KeyError::Unknown(self.to_string()))?;
        }
        Ok(v)
    }

    fn lookup_mut<'a>(&self, root: &'a mut toml::Value) -> Result<&'a mut toml::Value, KeyError> {
        let key = self.to_string();
        let mut v = root;
        for p in &self.path {
            v = v
                .get_mut(p.as_str())
                .ok_or_else(|| KeyError::Unknown(key.clone()))?;
        }
        match self.index {
            None => Ok(v),
            Some(index) => {
                let len = v.as_array().map_or(0, Vec::len);
                v.get_mut(index).ok_or(KeyError::Index { key, index, len })
            }
        }
    }

    /// The parameter's value in `params`.
    pub fn value_in(&self, params: &Params) -> Result<f64, KeyError> {
        let mut t = tree(params)?;
        let v = self.lookup_mut(&mut t)?;
        as_continuous(v, self)
    }

    /// `params` with this parameter set to `value`, validated.
    pub fn set_in(&self, params: &Params, value: f64) -> Result<Params, SetError> {
        set_all(params, &[(self.clone(), value)])
    }
}

/// `params` with every key set to its value, then validated once (so keys that must agree,
/// such as the gap and the contact clearance, can move together).
pub fn set_all(params: &Params, values: &[(ParamKey, f64)]) -> Result<Params, SetError> {
    let mut t = tree(params)?;
    for (key, value) in values {
        let v = key.lookup_mut(&mut t)?;
        as_continuous(v, key)?;
        *v = toml::Value::Float(*value);
    }
    let mut p: Params = t.try_into().map_err(|e: toml::de::Error| {
        SetError::Param(ParamError::Parse {
            path: values.first().map_or(String::new(), |(k, _)| k.to_string()),
            message: e.to_string(),
        })
    })?;
    for (key, _) in values {
        let key = key.to_string();
        if p.layout.is_some() && super::layout::DERIVED_KEYS.contains(&key.as_str()) {
            return Err(KeyError::Derived(key).into());
        }
    }
    p.apply_layout()?;
    p.validate()?;
    Ok(p)
}

/// Why a parameter could not be set.
#[derive(Debug, thiserror::Error)]
pub enum SetError {
    #[error(transparent)]
    Key(#[from] KeyError),
    #[error(transparent)]
    Param(#[from] ParamError),
}

fn tree(params: &Params) -> Result<toml::Value, KeyError> {
    toml::Value::try_from(params).map_err(|e| KeyError::Serialize(e.to_string()))
}

fn as_continuous(v: &toml::Value, key: &ParamKey) -> Result<f64, KeyError> {
    let not = |what| KeyError::NotContinuous {
        key: key.to_string(),
        what,
    };
    match v {
        toml::Value::Float(x) => Ok(*x),
        toml::Value::Integer(_) => Err(not("a whole number")),
        toml::Value::Boolean(_) => Err(not("a switch")),
        toml::Value::String(_) => Err(not("a name")),
        toml::Value::Array(_) => Err(not("an array (name an entry, e.g. key[0])")),
        _ => Err(not("a table")),
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ranges::FIELDS;

    #[test]
    fn every_bounded_field_is_a_key_with_its_value_in_range() {
        let p = Params::default();
        for f in FIELDS {
            let k = ParamKey::parse(f.key).unwrap();
            let v = k.value_in(&p).unwrap();
            assert_eq!(v, (f.get)(&p), "{}", f.key);
            let (lo, hi) = f.range.interval();
            assert!(v > lo && v <= hi, "{} = {v} outside ({lo}, {hi}]", f.key);
        }
    }

    #[test]
    fn keys_read_set_expand_and_refuse() {
        let p = Params::default();
        let k = ParamKey::parse("transformers.r_control_ohm").unwrap();
        let q = k.set_in(&p, 130.0).unwrap();
        assert_eq!(q.transformers.r_control_ohm, 130.0);
        assert_eq!(
            Params {
                transformers: p.transformers.clone(),
                ..q.clone()
            },
            p
        );
        let g = ParamKey::parse("realism.mismatch.u_gain[2]").unwrap();
        assert_eq!(g.set_in(&p, 0.02).unwrap().realism.mismatch.u_gain[2], 0.02);
        assert_eq!(g.range(), Some(Range::Open { hi: 0.5 }));
        let all = ParamKey::parse("realism.mismatch.demod_phase_rad").unwrap();
        assert_eq!(all.expand(&p).unwrap().len(), 6);
        // out of the validated range: named by the validation
        let e = k.set_in(&p, -1.0).unwrap_err().to_string();
        assert!(e.contains("transformers.r_control_ohm"), "{e}");
        for (text, says) in [
            ("gap_m", "not a parameter key"),
            ("electrodes.gap", "not a key"),
            ("numerics.magnus_steps_per_carrier", "whole number"),
            ("realism.adc.enabled", "switch"),
            ("realism.mismatch.u_gain[4]", "out of range"),
            ("realism.mismatch.u_gain[x]", "not a parameter key"),
        ] {
            let e = ParamKey::parse(text)
                .and_then(|k| k.expand(&p))
                .unwrap_err()
                .to_string();
            assert!(e.contains(says), "{text}: {e}");
        }
    }
}
