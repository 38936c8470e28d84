//! The Foxglove layout in `docs/foxglove/levsim-layout.json` (docs/live-view.md) opens on what
//! levsim publishes: every panel of the mosaic is configured, and every message path names a
//! levsim topic, a field of that topic's schema, and an index inside the field's array.
use std::collections::BTreeSet;

use levsim::record::schema::{self, Field, PayloadSchema};
use serde_json::Value;

fn layout() -> Value {
    let p = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/docs/foxglove/levsim-layout.json"
    );
    serde_json::from_str(&std::fs::read_to_string(p).expect("the layout file")).expect("JSON")
}

fn schema_of(topic: &str) -> Option<&'static PayloadSchema> {
    Some(match topic {
        "/zeta" => &schema::SENSOR_SAMPLE,
        "/u" => &schema::ACTUATOR_COMMAND,
        "/truth" => &schema::TRUTH_SAMPLE,
        "/controller" => &schema::CONTROLLER_TELEMETRY,
        "/status" => &schema::PLANT_STATUS,
        "/events" => &schema::EVENT_RECORD,
        _ => return None,
    })
}

/// Checks `/topic.field` or `/topic.field[i]` against the schemas; returns why not.
fn check_path(path: &str) -> Result<(), String> {
    let (topic, rest) = path
        .split_once('.')
        .ok_or_else(|| format!("{path}: no field"))?;
    let s = schema_of(topic).ok_or_else(|| format!("{path}: {topic} is not a levsim topic"))?;
    let (name, index) = match rest.split_once('[') {
        Some((n, i)) => {
            let i: usize = i
                .strip_suffix(']')
                .and_then(|i| i.parse().ok())
                .ok_or_else(|| format!("{path}: bad index"))?;
            (n, Some(i))
        }
        None => (rest, None),
    };
    let field = s
        .fields
        .iter()
        .find(|f| f.name() == name)
        .ok_or_else(|| format!("{path}: {topic} has no field {name}"))?;
    match (field, index) {
        (Field::F64s(_, len, _), Some(i)) if i < *len => Ok(()),
        (Field::F64s(_, len, _), _) => Err(format!("{path}: {name} needs an index below {len}")),
        (_, None) => Ok(()),
        (_, Some(_)) => Err(format!("{path}: {name} is not an array")),
    }
}

fn mosaic_panels(node: &Value, out: &mut Vec<String>) {
    match node {
        Value::String(id) => out.push(id.clone()),
        Value::Object(m) => {
            for k in ["first", "second"] {
                mosaic_panels(m.get(k).expect("a mosaic node has first and second"), out);
            }
            assert!(
                matches!(
                    m.get("direction").and_then(Value::as_str),
                    Some("row" | "column")
                ),
                "direction: {node}"
            );
        }
        other => panic!("not a mosaic node: {other}"),
    }
}

#[test]
fn the_layout_opens_on_levsim_topics() {
    let l = layout();
    for key in [
        "configById",
        "globalVariables",
        "userNodes",
        "playbackConfig",
        "layout",
    ] {
        assert!(l.get(key).is_some(), "top-level {key}");
    }
    assert!(l["playbackConfig"]["speed"].is_number());
    let configs = l["configById"].as_object().expect("configById");
    let mut panels = Vec::new();
    mosaic_panels(&l["layout"], &mut panels);
    // panels inside tabs are laid out by the tab
    for (id, cfg) in configs {
        if id.starts_with("Tab!") {
            for tab in cfg["tabs"].as_array().expect("tabs") {
                mosaic_panels(&tab["layout"], &mut panels);
            }
        }
    }
    let laid_out: BTreeSet<&String> = panels.iter().collect();
    let configured: BTreeSet<&String> = configs.keys().collect();
    assert_eq!(
        laid_out, configured,
        "every panel laid out is configured, and back"
    );

    let mut paths = Vec::new();
    for (id, cfg) in configs {
        if id.starts_with("Plot!") {
            let series = cfg["paths"].as_array().expect("plot paths");
            assert!(!series.is_empty(), "{id}");
            for p in series {
                paths.push(p["value"].as_str().expect("value").to_string());
                assert!(
                    p["label"].as_str().is_some_and(|s| s.contains('(')),
                    "a label with units: {p}"
                );
            }
        } else if id.starts_with("RawMessages!") {
            let t = cfg["topicPath"].as_str().expect("topicPath");
            assert!(schema_of(t).is_some(), "{id}: {t}");
        }
    }
    let bad: Vec<String> = paths.iter().filter_map(|p| check_path(p).err()).collect();
    assert!(bad.is_empty(), "{bad:#?}");
    // the Fig. 10 panels are there: v_z, v_φ, v_θ; z; φ, θ; x, y; and the commands
    for want in [
        "/controller.v[0]",
        "/controller.v[1]",
        "/controller.v[2]",
        "/truth.q[2]",
        "/truth.q[4]",
        "/truth.q[3]",
        "/truth.q[0]",
        "/truth.q[1]",
        "/u.u[0]",
        "/u.u[3]",
        "/status.missed_commands",
    ] {
        assert!(paths.iter().any(|p| p == want), "{want} is plotted");
    }
}

#[test]
fn the_path_check_catches_mistakes() {
    assert!(check_path("/truth.q[4]").is_ok());
    assert!(check_path("/truth.q[5]").is_err());
    assert!(check_path("/truth.z").is_err());
    assert!(check_path("/viz/nothing.q[0]").is_err());
    assert!(check_path("/status.missed_commands[0]").is_err());
    assert!(check_path("/truth.q").is_err());
}
