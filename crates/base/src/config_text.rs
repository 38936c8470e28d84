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

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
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
}
