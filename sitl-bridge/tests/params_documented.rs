//! The parameter tables in sitl-bridge/README.md are the ones the bridge serves:
//! the autopilot's own (`AUTOPILOT_PARAMS`) and the flight controller's
//! (`ControlParams::param_defs()`), every parameter and only those, with its unit,
//! range and default. A parameter added, retuned or moved in the code without its
//! line in the README (or the other way round) fails here.

use sitl_bridge::autopilot::params::AUTOPILOT_PARAMS;
use sitl_bridge::control::ControlParams;

/// A documented parameter: name, unit, min, max, and the default when the table
/// gives a number.
#[derive(Debug, PartialEq)]
struct Row {
    name: String,
    unit: String,
    min: f64,
    max: f64,
    default: Option<f64>,
}

fn num(s: &str) -> Option<f64> {
    s.trim().replace('−', "-").parse().ok()
}

/// "200–300000", "−90–90" → (min, max) (an en dash between the two).
fn range(s: &str) -> (f64, f64) {
    let s = s.trim().replace('−', "-");
    let (lo, hi) = s
        .split_once('–')
        .unwrap_or_else(|| panic!("range `{s}` in the README's parameter table"));
    (
        lo.parse().unwrap_or_else(|_| panic!("range `{s}`")),
        hi.parse().unwrap_or_else(|_| panic!("range `{s}`")),
    )
}

/// Cell `i` of `n` values written "a / b / c", or one value for all.
fn nth(cell: &str, i: usize, n: usize) -> &str {
    let parts: Vec<&str> = cell.split(" / ").collect();
    if parts.len() == n { parts[i] } else { cell }
}

/// The rows of the README table whose header starts with `header`.
fn documented(header: &str) -> Vec<Row> {
    let text = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/README.md"))
        .expect("sitl-bridge/README.md");
    let mut lines = text.lines();
    lines
        .by_ref()
        .find(|l| l.starts_with(header))
        .unwrap_or_else(|| panic!("no README table headed `{header}`"));
    let mut rows = Vec::new();
    for line in lines.skip(1).take_while(|l| l.starts_with('|')) {
        let cells: Vec<&str> = line.trim_matches('|').split('|').map(str::trim).collect();
        assert!(cells.len() >= 5, "short row: {line}");
        let parts: Vec<&str> = cells[0].split(" / ").collect();
        let stem = parts[0].rsplit_once('_').map_or("", |(s, _)| s);
        let names: Vec<String> = std::iter::once(parts[0].to_string())
            .chain(parts[1..].iter().map(|suffix| format!("{stem}{suffix}")))
            .collect();
        let n = names.len();
        for (i, name) in names.into_iter().enumerate() {
            let unit = nth(cells[1], i, n);
            let (min, max) = range(nth(cells[2], i, n));
            rows.push(Row {
                name,
                unit: if unit == "—" {
                    String::new()
                } else {
                    unit.to_string()
                },
                min,
                max,
                default: num(nth(cells[3], i, n)),
            });
        }
    }
    rows
}

#[test]
fn the_documented_autopilot_parameters_are_the_ones_served() {
    let doc = documented("| name | unit | range | default | meaning |");
    let mut doc_names: Vec<&str> = doc.iter().map(|r| r.name.as_str()).collect();
    let mut code_names: Vec<&str> = AUTOPILOT_PARAMS.iter().map(|d| d.name).collect();
    doc_names.sort_unstable();
    code_names.sort_unstable();
    assert_eq!(doc_names, code_names, "parameters documented vs served");
    for d in AUTOPILOT_PARAMS {
        let row = doc.iter().find(|r| r.name == d.name).expect("documented");
        let want = Row {
            name: d.name.to_string(),
            unit: d.unit.to_string(),
            min: d.min,
            max: d.max,
            // A default the table gives in words (SYSID_THISMAV's "sysid", the
            // GPS knobs' "the world's receiver") is not compared.
            default: row.default.map(|_| d.default),
        };
        assert_eq!(row, &want, "README row vs AUTOPILOT_PARAMS for {}", d.name);
    }
}

#[test]
fn the_documented_controller_parameters_are_the_ones_served() {
    let doc = documented("| controller parameter | unit | range | default | meaning |");
    let defs = ControlParams::param_defs();
    let mut doc_names: Vec<&str> = doc.iter().map(|r| r.name.as_str()).collect();
    let mut code_names: Vec<&str> = defs.iter().map(|d| d.name).collect();
    doc_names.sort_unstable();
    code_names.sort_unstable();
    assert_eq!(
        doc_names, code_names,
        "controller parameters documented vs served"
    );
    for d in defs {
        let row = doc.iter().find(|r| r.name == d.name).expect("documented");
        let want = Row {
            name: d.name.to_string(),
            unit: d.unit.to_string(),
            min: f64::from(d.min),
            max: f64::from(d.max),
            default: Some(f64::from(d.default)),
        };
        // The README writes numbers as printed (%g); compare at f32 precision.
        let close = |a: f64, b: f64| (a - b).abs() <= 1e-6 * b.abs().max(1.0);
        assert!(
            row.name == want.name
                && row.unit == want.unit
                && close(row.min, want.min)
                && close(row.max, want.max)
                && row.default.is_some_and(|x| close(x, f64::from(d.default))),
            "README row {row:?} vs param_defs() {want:?}"
        );
    }
}
