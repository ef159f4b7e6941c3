//! The parameter table in companion/README.md is the one the PARAM protocol serves:
//! every parameter, and only those, with its default, range, unit and type. A
//! parameter added, retuned or retyped in `companion::params` without its line in
//! the README (or the other way round) fails here.

use companion::params::Params;
use mavlink::dialects::ardupilotmega::MavParamType;

/// A documented row: (name, default, min, max, unit, type).
type Row = (String, f32, f32, f32, String, String);

/// "−2", "0.9", "±100" → numbers (the README writes a Unicode minus).
fn num(s: &str) -> f32 {
    s.trim()
        .replace('−', "-")
        .parse()
        .unwrap_or_else(|e| panic!("`{s}` in the README's parameter table: {e}"))
}

/// "1..50", "−40..30", "±100" → (min, max).
fn range(s: &str) -> (f32, f32) {
    let s = s.trim();
    if let Some(m) = s.strip_prefix('±') {
        let m = num(m);
        return (-m, m);
    }
    let (lo, hi) = s
        .split_once("..")
        .unwrap_or_else(|| panic!("range `{s}` in the README's parameter table"));
    (num(lo), num(hi))
}

/// The rows of the table headed `| name | default | range | unit | type | meaning |`,
/// with "FOLL_OFS_X / _Y / _Z | −2 / 0 / 0" split into its three parameters.
fn documented() -> Vec<Row> {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
        .expect("companion/README.md");
    let mut lines = text.lines();
    lines
        .by_ref()
        .find(|l| l.starts_with("| name | default | range | unit | type | meaning |"))
        .expect("the README's parameter table");
    let mut rows = Vec::new();
    for line in lines.skip(1).take_while(|l| l.starts_with('|')) {
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        assert!(cells.len() >= 6, "short row: {line}");
        let (lo, hi) = range(cells[2]);
        let names: Vec<String> = {
            let parts: Vec<&str> = cells[0].split(" / ").collect();
            let stem = parts[0].rsplit_once('_').map_or("", |(s, _)| s);
            std::iter::once(parts[0].to_string())
                .chain(parts[1..].iter().map(|suffix| format!("{stem}{suffix}")))
                .collect()
        };
        let defaults: Vec<f32> = cells[1].split(" / ").map(num).collect();
        assert_eq!(names.len(), defaults.len(), "row: {line}");
        for (name, default) in names.into_iter().zip(defaults) {
            rows.push((
                name,
                default,
                lo,
                hi,
                cells[3].to_string(),
                cells[4].to_string(),
            ));
        }
    }
    rows
}

fn type_name(t: MavParamType) -> &'static str {
    match t {
        MavParamType::MAV_PARAM_TYPE_REAL32 => "REAL32",
        MavParamType::MAV_PARAM_TYPE_INT32 => "INT32",
        _ => "other",
    }
}

#[test]
fn the_documented_parameter_table_is_the_one_served() {
    let doc = documented();
    let table: Vec<Row> = Params::new()
        .iter()
        .map(|(s, _)| {
            (
                s.name.to_string(),
                s.default,
                s.min,
                s.max,
                s.unit.to_string(),
                type_name(s.param_type).to_string(),
            )
        })
        .collect();
    let mut doc_sorted = doc.clone();
    doc_sorted.sort_by(|a, b| a.0.cmp(&b.0));
    let mut table_sorted = table.clone();
    table_sorted.sort_by(|a, b| a.0.cmp(&b.0));
    let names = |rows: &[Row]| rows.iter().map(|r| r.0.clone()).collect::<Vec<_>>();
    assert_eq!(
        names(&doc_sorted),
        names(&table_sorted),
        "parameters documented vs served"
    );
    for (d, t) in doc_sorted.iter().zip(&table_sorted) {
        assert_eq!(d, t, "README row vs companion::params for {}", t.0);
    }
}
