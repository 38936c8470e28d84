//! One-line TOML errors that name the line and the key path, e.g.
//! `line 2, key electrodes.gap_m: invalid type: string "abc", expected f64`, for the plant
//! and controller configurations (README, "Reliability").

/// The key path and line of `e` in `text`, followed by toml's message, on one line.
pub fn describe(e: &toml::de::Error, text: &str) -> String {
    let message = one_line(e.message());
    let Some(span) = e.span() else {
        return message;
    };
    let start = span.start.min(text.len());
    let line_no = text[..start].matches('\n').count() + 1;
    match key_path(text, start) {
        Some(key) => format!("line {line_no}, key {key}: {message}"),
        None => format!("line {line_no}: {message}"),
    }
}

/// Parses `text` as `T` and refuses an array longer than the field it fills: serde fills a
/// fixed-size array from the first entries and would ignore the rest (`u_gain` with 5
/// entries, or junk after the sixth). The error names the key path and both lengths.
pub fn from_toml_exact<T: serde::de::DeserializeOwned + serde::Serialize>(
    text: &str,
) -> Result<T, String> {
    let parsed: T = toml::from_str(text).map_err(|e| describe(&e, text))?;
    let (Ok(given), Ok(used)) = (
        toml::from_str::<toml::Table>(text),
        toml::Value::try_from(&parsed),
    ) else {
        return Ok(parsed);
    };
    match surplus(&toml::Value::Table(given), &used, "") {
        Some(e) => Err(e),
        None => Ok(parsed),
    }
}

/// The first array of `given` longer than its counterpart in `used` (the value as parsed and
/// written back), as `key K: N entries, expected M`.
fn surplus(given: &toml::Value, used: &toml::Value, path: &str) -> Option<String> {
    let at = |k: &str| {
        if path.is_empty() {
            k.to_string()
        } else {
            format!("{path}.{k}")
        }
    };
    match (given, used) {
        (toml::Value::Table(g), toml::Value::Table(u)) => g
            .iter()
            .find_map(|(k, gv)| u.get(k).and_then(|uv| surplus(gv, uv, &at(k)))),
        (toml::Value::Array(g), toml::Value::Array(u)) if g.len() > u.len() => Some(format!(
            "key {path}: {} entries, expected {}",
            g.len(),
            u.len()
        )),
        (toml::Value::Array(g), toml::Value::Array(u)) => g
            .iter()
            .zip(u)
            .enumerate()
            .find_map(|(i, (gv, uv))| surplus(gv, uv, &format!("{path}[{i}]"))),
        _ => None,
    }
}

/// A number as an error shows it: plainly when it is of everyday size, in exponent notation
/// otherwise, so 1e308 is not 309 digits.
#[derive(Debug, Clone, Copy)]
pub struct Num(pub f64);

impl std::fmt::Display for Num {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let a = self.0.abs();
        if a == 0.0 || !a.is_finite() || (1e-4..1e15).contains(&a) {
            write!(f, "{}", self.0)
        } else {
            write!(f, "{:e}", self.0)
        }
    }
}

/// Longest word an error quotes from a file (characters); longer ones are cut.
const MAX_QUOTED: usize = 80;

/// One line, each over-long word (a 50 MB string in a config) cut to [`MAX_QUOTED`]
/// characters and said how long it was.
fn one_line(s: &str) -> String {
    s.split_whitespace()
        .map(|w| {
            let n = w.chars().count();
            if n <= MAX_QUOTED {
                w.to_string()
            } else {
                let head: String = w.chars().take(MAX_QUOTED).collect();
                format!("{head}… ({n} characters)")
            }
        })
        .collect::<Vec<_>>()
        .join(" ")
}

/// `table.key` for the byte offset `at`: the last `[table]` / `[[table]]` header before it
/// and the key of its line (`key = …`), when there is one.
fn key_path(text: &str, at: usize) -> Option<String> {
    let before = &text[..at];
    let line_start = before.rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[at..].find('\n').map_or(text.len(), |i| at + i);
    let line = &text[line_start..line_end];
    let key = line
        .split_once('=')
        .map(|(k, _)| k.trim().trim_matches('"').to_string())
        .filter(|k| !k.is_empty() && !k.starts_with('['));
    let table = before[..line_start].lines().rev().find_map(|l| {
        let l = l.split('#').next().unwrap_or_default().trim();
        l.starts_with('[')
            .then(|| l.trim_matches(|c| c == '[' || c == ']').trim().to_string())
    });
    match (table, key) {
        (Some(t), Some(k)) => Some(format!("{t}.{k}")),
        (None, Some(k)) => Some(k),
        (Some(t), None) => Some(t),
        (None, None) => None,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    // a document shaped like the plant parameters (sections, an array of tables)
    #[derive(Debug, serde::Deserialize)]
    #[allow(dead_code)]
    struct Doc {
        electrodes: Option<Electrodes>,
        disk: Option<Disk>,
        faults: Option<Vec<Fault>>,
    }
    #[derive(Debug, serde::Deserialize)]
    #[allow(dead_code)]
    struct Electrodes {
        gap_m: f64,
    }
    #[derive(Debug, serde::Deserialize)]
    #[allow(dead_code)]
    struct Disk {
        radius_m: f64,
    }
    #[derive(Debug, serde::Deserialize)]
    #[allow(dead_code)]
    struct Fault {
        at_s: f64,
    }

    fn err(text: &str) -> String {
        let e = toml::from_str::<Doc>(text).expect_err(text);
        describe(&e, text)
    }

    #[test]
    fn type_errors_name_line_and_key() {
        let e = err("# plant\n[electrodes]\ngap_m = \"abc\"\n");
        assert!(
            e.starts_with("line 3, key electrodes.gap_m: invalid type"),
            "{e}"
        );
        let e = err("[disk]\nradius_m = 1.0\n[[faults]]\nat_s = \"x\"\n");
        assert!(e.contains("line 4, key faults.at_s"), "{e}");
        let e = err("[disk\n");
        assert!(e.starts_with("line 1"), "{e}");
        assert_eq!(e.lines().count(), 1, "{e}");
    }

    #[derive(Debug, serde::Deserialize, serde::Serialize)]
    #[serde(deny_unknown_fields, default)]
    struct Fixed {
        gain: [f64; 4],
        faults: Vec<Gains>,
    }
    #[derive(Debug, Default, serde::Deserialize, serde::Serialize)]
    struct Gains {
        g: [f64; 2],
    }
    impl Default for Fixed {
        fn default() -> Self {
            Self {
                gain: [0.0; 4],
                faults: vec![],
            }
        }
    }

    #[test]
    fn an_array_longer_than_its_field_is_refused_by_key() {
        assert!(from_toml_exact::<Fixed>("gain = [1.0, 2.0, 3.0, 4.0]\n").is_ok());
        assert_eq!(
            from_toml_exact::<Fixed>("gain = [1.0, 2.0, 3.0, 4.0, 5.0]\n").unwrap_err(),
            "key gain: 5 entries, expected 4"
        );
        assert_eq!(
            from_toml_exact::<Fixed>("gain = [1.0, 2.0, 3.0, 4.0, \"junk\"]\n").unwrap_err(),
            "key gain: 5 entries, expected 4"
        );
        let e = from_toml_exact::<Fixed>(
            "[[faults]]\ng = [1.0, 2.0]\n[[faults]]\ng = [1.0, 2.0, 3.0]\n",
        )
        .unwrap_err();
        assert_eq!(e, "key faults[1].g: 3 entries, expected 2");
        // too short stays serde's own error, with its line
        let e = from_toml_exact::<Fixed>("gain = [1.0]\n").unwrap_err();
        assert!(e.starts_with("line 1, key gain"), "{e}");
    }

    #[test]
    fn errors_quote_huge_values_briefly() {
        assert_eq!(Num(1e308).to_string(), "1e308");
        assert_eq!(Num(-2.5e-300).to_string(), "-2.5e-300");
        assert_eq!(Num(0.02).to_string(), "0.02");
        assert_eq!(Num(134e-6).to_string(), "0.000134");
        let text = format!("[electrodes]\ngap_m = \"{}\"\n", "A".repeat(50_000_000));
        let e = err(&text);
        assert!(e.len() < 300, "{} bytes", e.len());
        assert!(
            e.contains("(50000003 characters)"),
            "{}",
            &e[..e.len().min(300)]
        );
    }
}
