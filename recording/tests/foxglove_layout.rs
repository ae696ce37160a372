//! The Foxglove layout in `docs/` only names topics and fields that recordings have, so every
//! plot in it shows data when a recording is opened.

use fes_recording::fields::fields;
use fes_recording::recording::topic_of;
use fes_shared::messages::{Calibration, Command, Estimate, Message, Sample, Status};

fn field_names<M: Message>() -> (String, Vec<String>) {
    (
        topic_of::<M>(),
        fields::<M>().into_iter().map(|f| f.name).collect(),
    )
}

#[test]
fn every_path_of_the_layout_exists_in_a_recording() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../docs/foxglove-layout.json"
    ))
    .unwrap();
    let layout: serde_json::Value = serde_json::from_str(&text).unwrap();
    let known = [
        field_names::<Sample>(),
        field_names::<Estimate>(),
        field_names::<Command>(),
        field_names::<Calibration>(),
        field_names::<Status>(),
    ];
    let panels = layout["configById"].as_object().unwrap();
    let mut checked = 0;
    for (id, panel) in panels {
        if let Some(topic) = panel.get("topicPath").and_then(|t| t.as_str()) {
            assert!(
                known.iter().any(|(t, _)| t == topic),
                "{id}: no topic {topic}"
            );
            checked += 1;
        }
        for p in panel
            .get("paths")
            .and_then(|p| p.as_array())
            .into_iter()
            .flatten()
        {
            let value = p["value"].as_str().unwrap();
            let (topic, field) = value.split_once('.').unwrap();
            let field = field.split('[').next().unwrap();
            let (_, names) = known
                .iter()
                .find(|(t, _)| t == topic)
                .unwrap_or_else(|| panic!("{id}: no topic {topic}"));
            assert!(
                names.iter().any(|n| n == field),
                "{id}: {topic} has no {field}"
            );
            checked += 1;
        }
    }
    assert!(checked >= 10, "only {checked} paths");
    // Every panel of the configuration is placed in the layout tree.
    let tree = layout["layout"].to_string();
    for id in panels.keys() {
        assert!(tree.contains(&format!("\"{id}\"")), "{id} is not placed");
    }
}
