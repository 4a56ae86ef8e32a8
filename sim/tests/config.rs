//! The TOML configuration: defaults, the documented example, and clear errors for broken input.

use gustpilot_sim::{FieldSource, SimConfig, SimModel};

#[test]
fn the_example_file_documents_exactly_the_defaults() {
    let text = include_str!("../../config/sim.example.toml");
    let cfg = SimConfig::from_toml_str(text).unwrap();
    assert_eq!(cfg, SimConfig::default());
}

#[test]
fn an_empty_document_is_the_default_config() {
    assert_eq!(SimConfig::from_toml_str("").unwrap(), SimConfig::default());
}

#[test]
fn wind_sections_parse() {
    let cfg = SimConfig::from_toml_str(
        r#"
        [wind]
        field = "hemicyl"
        [wind.gust]
        start_s = 1.0
        [wind.random_gusts]
        force_n = [0.5, 2.0]
        shape = "one_minus_cosine"
        "#,
    )
    .unwrap();
    assert_eq!(cfg.wind.field, Some(FieldSource::Hemicyl));
    assert_eq!(cfg.wind.gust.unwrap().start_s, 1.0);
    assert_eq!(cfg.wind.random_gusts.unwrap().force_n, [0.5, 2.0]);
    let cfg = SimConfig::from_toml_str(
        "[wind.random_gusts]\nelevation_deg = [-30.0, 30.0]\n[wind.dryden]\nairspeed_m_s = 8.0\n",
    )
    .unwrap();
    assert_eq!(
        cfg.wind.random_gusts.unwrap().elevation_deg,
        Some([-30.0, 30.0])
    );
    assert_eq!(cfg.wind.dryden.unwrap().airspeed_m_s, 8.0);
    let cfg = SimConfig::from_toml_str("[wind]\nfield = { file = \"/x/y.txt\" }").unwrap();
    assert_eq!(cfg.wind.field, Some(FieldSource::File("/x/y.txt".into())));
}

fn error_of(text: &str) -> String {
    SimConfig::from_toml_str(text).unwrap_err().to_string()
}

#[test]
fn broken_configs_name_the_field() {
    let cases = [
        ("[airframe]\nmass_kg = 0.0", "airframe.mass_kg"),
        ("[airframe]\nmass_kg = -1.5", "airframe.mass_kg"),
        ("[airframe]\nmass_kg = nan", "airframe.mass_kg"),
        (
            "[airframe]\ninertia_kg_m2 = [0.03, 0.0, 0.1]",
            "airframe.inertia_kg_m2.y",
        ),
        ("[airframe]\nrotors = []", "airframe.rotors"),
        ("physics_dt_s = 0.003", "physics_dt_s"),
        ("physics_dt_s = 0.0", "physics_dt_s"),
        ("[controller]\nrate_hz = 0.0", "controller.rate_hz"),
        (
            "[wind]\nwind_speed_mean_m_s = inf",
            "wind.wind_speed_mean_m_s",
        ),
        ("[airframe]\nmass = 1.5", "mass"), // unknown field (typo)
        ("[airframe]\nmass_kg = \"heavy\"", "mass_kg"), // wrong type
    ];
    for (text, field) in cases {
        let e = error_of(text);
        assert!(e.contains(field), "`{text}` -> `{e}` should name `{field}`");
    }
}

#[test]
fn a_broken_wind_file_is_a_clear_error() {
    let dir = std::env::temp_dir().join(format!("gustpilot-cfg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("broken.txt");
    let full = include_str!("../data/wind_field_hemicyl.txt");
    std::fs::write(&path, &full[..full.len() / 2]).unwrap(); // truncated
    let mut cfg = SimConfig::default();
    cfg.wind.field = Some(FieldSource::File(path.clone()));
    let e = SimModel::new(&cfg).unwrap_err().to_string();
    assert!(
        e.contains("wind field") && (e.contains("`u`") || e.contains("`v`") || e.contains("`w`")),
        "{e}"
    );
    cfg.wind.field = Some(FieldSource::File(dir.join("missing.txt")));
    let e = SimModel::new(&cfg).unwrap_err().to_string();
    assert!(e.contains("missing.txt"), "{e}");
    std::fs::remove_dir_all(dir).unwrap();
}
