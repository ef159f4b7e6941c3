//! `rf-synth`: write a synthetic SigMF recording of what an airframe's array receives.

use clap::Parser;
use rf_model::sigmf::{SigmfMeta, SigmfWriter, SourceAnnotation};
use rf_model::synth::{
    GroundReflection, Noise, Polarization, Reflectivity, Source, SynthConfig, Synthesizer, Waveform,
};
use rf_model::{ArrayGeometry, C64, Direction, IfcId, load_airframe_array};
use std::path::PathBuf;
use std::process::ExitCode;

/// Write a synthetic SigMF recording (BASE.sigmf-meta + BASE.sigmf-data, cf32_le,
/// interleaved by sample) of sources received by an airframe's antenna array.
///
/// Example: two leaders' beacons and a noise-like interferer, SNR 10 dB per element:
///
///   rf-synth --airframe config/airframes/default.toml --out rec --snapshots 65536
///     --source 45,0,10,ifc:1.0 --source 60,0,10,ifc:2.1 --source 150,0,10 --seed 1
#[derive(Parser, Debug)]
#[command(name = "rf-synth", version, verbatim_doc_comment)]
struct Args {
    /// Airframe file whose `[array]` section gives the array [default: the built-in
    /// default array, the same as config/airframes/default.toml].
    #[arg(long, value_name = "FILE")]
    airframe: Option<PathBuf>,

    /// Output base path: writes BASE.sigmf-meta and BASE.sigmf-data.
    #[arg(long, value_name = "BASE")]
    out: PathBuf,

    /// Number of snapshots (samples per element) to write.
    #[arg(long, default_value_t = 65536, value_name = "K")]
    snapshots: u64,

    /// A source: AZ_DEG,EL_DEG,POWER_DBM[,WAVEFORM[,RANGE_M]]. Azimuth clockwise from
    /// the nose, elevation above the body x–y plane, power received per element.
    /// WAVEFORM is `gaussian` (default), `ifc:T.G` (that leader's beacon) or `tone:HZ`
    /// (offset from the carrier). RANGE_M enables the ground reflection for this
    /// source. Repeat for several sources.
    #[arg(long = "source", value_name = "SPEC", value_parser = parse_source)]
    sources: Vec<Source>,

    /// Noise power per element, dBm (the SNR of a source is its power minus this).
    #[arg(
        long,
        default_value_t = 0.0,
        value_name = "DBM",
        allow_hyphen_values = true
    )]
    noise_dbm: f64,

    /// Thermal noise instead: BANDWIDTH_HZ,NOISE_FIGURE_DB (−174 dBm/Hz + 10·log10 B + NF).
    #[arg(long, value_name = "B_HZ,NF_DB", conflicts_with = "noise_dbm", value_parser = parse_thermal)]
    thermal: Option<Noise>,

    /// Complex sample rate, samples/s.
    #[arg(long, default_value_t = 2.0e6, value_name = "HZ")]
    sample_rate: f64,

    /// IFC chip rate, chips/s (at most the sample rate).
    #[arg(long, default_value_t = 1.0e6, value_name = "HZ")]
    chip_rate: f64,

    /// Flat ground this many metres below the array: sources with a RANGE_M get a
    /// reflected path (Fresnel coefficient of average ground, ε_r 15, σ 0.005 S/m,
    /// vertical polarisation, unless --ground-coefficient is given).
    #[arg(long, value_name = "M")]
    ground_height: Option<f64>,

    /// Real reflection coefficient of the ground instead of Fresnel (e.g. -1).
    #[arg(
        long,
        value_name = "GAMMA",
        requires = "ground_height",
        allow_hyphen_values = true
    )]
    ground_coefficient: Option<f64>,

    /// Seed of all randomness: the same seed gives the same recording.
    #[arg(long, default_value_t = 1)]
    seed: u64,
}

fn parse_source(spec: &str) -> Result<Source, String> {
    let parts: Vec<&str> = spec.split(',').map(str::trim).collect();
    if !(3..=5).contains(&parts.len()) {
        return Err(format!(
            "`{spec}`: expected AZ_DEG,EL_DEG,POWER_DBM[,WAVEFORM[,RANGE_M]]"
        ));
    }
    let num = |i: usize, what: &str| -> Result<f64, String> {
        parts[i]
            .parse::<f64>()
            .ok()
            .filter(|x| x.is_finite())
            .ok_or_else(|| format!("`{spec}`: {what} `{}` is not a number", parts[i]))
    };
    let az = num(0, "azimuth")?;
    let el = num(1, "elevation")?;
    if !(-90.0..=90.0).contains(&el) {
        return Err(format!(
            "`{spec}`: elevation {el} is outside −90 ..= 90 degrees"
        ));
    }
    let power_dbm = num(2, "power")?;
    let waveform = match parts.get(3).copied() {
        None | Some("gaussian") => Waveform::Gaussian,
        Some(w) if w.starts_with("ifc:") => {
            let id: IfcId = w[4..].parse().map_err(|e| format!("`{spec}`: {e}"))?;
            Waveform::Ifc { id }
        }
        Some(w) if w.starts_with("tone:") => Waveform::Tone {
            freq_offset_hz: w[5..]
                .parse::<f64>()
                .ok()
                .filter(|x| x.is_finite())
                .ok_or_else(|| {
                    format!("`{spec}`: tone offset `{}` is not a number (Hz)", &w[5..])
                })?,
        },
        Some(w) => {
            return Err(format!(
                "`{spec}`: waveform `{w}` is not one of `gaussian`, `ifc:T.G`, `tone:HZ`"
            ));
        }
    };
    let range_m = match parts.get(4) {
        None => None,
        Some(_) => {
            let r = num(4, "range")?;
            if r <= 0.0 {
                return Err(format!("`{spec}`: range {r} must be > 0 metres"));
            }
            Some(r)
        }
    };
    Ok(Source {
        dir: Direction::new(az, el),
        power_dbm,
        waveform,
        range_m,
    })
}

fn parse_thermal(spec: &str) -> Result<Noise, String> {
    let (b, nf) = spec
        .split_once(',')
        .ok_or_else(|| format!("`{spec}`: expected BANDWIDTH_HZ,NOISE_FIGURE_DB"))?;
    let bandwidth_hz: f64 = b
        .trim()
        .parse()
        .map_err(|_| format!("`{spec}`: bandwidth `{b}` is not a number"))?;
    let noise_figure_db: f64 = nf
        .trim()
        .parse()
        .map_err(|_| format!("`{spec}`: noise figure `{nf}` is not a number"))?;
    if !(bandwidth_hz.is_finite() && bandwidth_hz > 0.0) {
        return Err(format!("`{spec}`: bandwidth must be > 0 Hz"));
    }
    Ok(Noise::Thermal {
        bandwidth_hz,
        noise_figure_db,
    })
}

/// Snapshots generated and written at a time, to keep memory flat on long recordings.
const BLOCK: u64 = 16384;

fn run(args: Args) -> Result<String, String> {
    let array = match &args.airframe {
        Some(p) => load_airframe_array(p).map_err(|e| e.to_string())?,
        None => ArrayGeometry::default_airframe(),
    };
    let noise = args.thermal.unwrap_or(Noise::PowerDbm(args.noise_dbm));
    let ground = match args.ground_height {
        None => None,
        Some(h) => Some(GroundReflection {
            array_height_m: h,
            reflectivity: match args.ground_coefficient {
                Some(g) => Reflectivity::Coefficient(C64::new(g, 0.0)),
                None => Reflectivity::Fresnel {
                    rel_permittivity: 15.0,
                    conductivity_s_per_m: 0.005,
                    polarization: Polarization::Vertical,
                },
            },
        }),
    };
    let cfg = SynthConfig {
        sample_rate_hz: args.sample_rate,
        chip_rate_hz: args.chip_rate,
        noise,
        ground,
    };
    let mut syn = Synthesizer::new(array.clone(), args.sources.clone(), cfg, args.seed)
        .map_err(|e| e.to_string())?;
    let mut meta = SigmfMeta::new(args.sample_rate, array.freq_hz, &array);
    meta.description = Some(format!(
        "rf-synth: {} source(s), noise {:.1} dBm per element, seed {}",
        args.sources.len(),
        noise.power_dbm(),
        args.seed
    ));
    meta.ifc_chip_rate_hz = Some(args.chip_rate);
    let mut w = SigmfWriter::create(&args.out, meta).map_err(|e| e.to_string())?;
    let mut left = args.snapshots;
    while left > 0 {
        let n = left.min(BLOCK);
        let block = syn.next_block(n as usize).map_err(|e| e.to_string())?;
        w.write_block(&block).map_err(|e| e.to_string())?;
        left -= n;
    }
    for s in &args.sources {
        w.annotate(SourceAnnotation {
            sample_start: 0,
            sample_count: Some(args.snapshots),
            dir: s.dir,
            range_m: s.range_m,
            power_dbm: Some(s.power_dbm),
            waveform: Some(s.waveform),
        });
    }
    let (meta_path, data_path) = w.finish().map_err(|e| e.to_string())?;
    let mib = (args.snapshots * array.len() as u64 * 8) as f64 / (1 << 20) as f64;
    Ok(format!(
        "wrote {} and {} ({} elements × {} snapshots, {mib:.1} MiB, {} sources)",
        meta_path.display(),
        data_path.display(),
        array.len(),
        args.snapshots,
        args.sources.len()
    ))
}

fn main() -> ExitCode {
    match run(Args::parse()) {
        Ok(msg) => {
            println!("{msg}");
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("rf-synth: {e}");
            ExitCode::FAILURE
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn source_specs_parse_with_waveform_and_range() {
        let s = parse_source("45,0,10,ifc:1.0").unwrap();
        assert_eq!(s.dir, Direction::new(45.0, 0.0));
        assert_eq!(s.power_dbm, 10.0);
        assert_eq!(
            s.waveform,
            Waveform::Ifc {
                id: IfcId::SWARM_LEADER
            }
        );
        assert_eq!(s.range_m, None);
        let s = parse_source("-30, 5, -3").unwrap();
        assert_eq!((s.dir.az_deg, s.waveform), (330.0, Waveform::Gaussian));
        let s = parse_source("10,2,0,tone:1000,50").unwrap();
        assert_eq!(
            s.waveform,
            Waveform::Tone {
                freq_offset_hz: 1000.0
            }
        );
        assert_eq!(s.range_m, Some(50.0));
    }

    #[test]
    fn bad_source_specs_say_what_is_wrong() {
        let cases = [
            ("45,0", "expected AZ_DEG,EL_DEG,POWER_DBM"),
            ("x,0,10", "azimuth `x` is not a number"),
            ("45,95,10", "elevation 95 is outside"),
            ("45,0,10,ifc:1.7", "IFC 1.7 has no code"),
            ("45,0,10,chirp", "waveform `chirp` is not one of"),
            ("45,0,10,gaussian,-5", "range -5 must be > 0"),
        ];
        for (spec, want) in cases {
            let e = parse_source(spec).unwrap_err();
            assert!(e.contains(want), "{spec}: {e}");
        }
    }

    #[test]
    fn writes_a_recording_that_reads_back() {
        let dir = std::env::temp_dir().join(format!("rf-synth-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let out = dir.join("rec");
        let args = Args::parse_from([
            "rf-synth",
            "--out",
            out.to_str().unwrap(),
            "--snapshots",
            "20000",
            "--source",
            "45,0,10,ifc:1.0",
            "--source",
            "150,0,10",
            "--noise-dbm",
            "-3",
        ]);
        let msg = run(args).unwrap();
        assert!(msg.contains("16 elements × 20000 snapshots"), "{msg}");
        let mut r = rf_model::SigmfReader::open(&out).unwrap();
        assert_eq!(r.num_snapshots(), 20000);
        assert_eq!(r.meta().sources.len(), 2);
        let mut total = 0;
        while let Some(b) = r.read_block(4096).unwrap() {
            total += b.ncols();
        }
        assert_eq!(total, 20000);
    }

    #[test]
    fn thermal_noise_and_noise_dbm_exclude_each_other() {
        let ok = Args::try_parse_from(["rf-synth", "--out", "x", "--thermal", "1e6,6"]).unwrap();
        let Some(Noise::Thermal {
            bandwidth_hz,
            noise_figure_db,
        }) = ok.thermal
        else {
            panic!("thermal noise expected");
        };
        assert_eq!((bandwidth_hz, noise_figure_db), (1e6, 6.0));
        let both = [
            "rf-synth",
            "--out",
            "x",
            "--thermal",
            "1e6,6",
            "--noise-dbm",
            "-90",
        ];
        let e = Args::try_parse_from(both).unwrap_err().to_string();
        assert!(e.contains("cannot be used with"), "{e}");
        let e = Args::try_parse_from(["rf-synth", "--out", "x", "--thermal", "1e6"]).unwrap_err();
        assert!(
            e.to_string()
                .contains("expected BANDWIDTH_HZ,NOISE_FIGURE_DB"),
            "{e}"
        );
    }

    #[test]
    fn a_bad_airframe_is_reported_with_its_location() {
        let dir = std::env::temp_dir().join(format!("rf-synth-af-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let af = dir.join("bad.toml");
        std::fs::write(&af, "name = \"b\"\ndescription = \"d\"\n[array]\ncarrier_hz = -1.0\n[array.ula]\nelements = 2\nspacing_m = 0.06\n").unwrap();
        let out = dir.join("rec");
        let args = Args::parse_from([
            "rf-synth",
            "--airframe",
            af.to_str().unwrap(),
            "--out",
            out.to_str().unwrap(),
        ]);
        let e = run(args).unwrap_err();
        assert!(
            e.contains("bad.toml:4: `array.carrier_hz` = -1 is out of range"),
            "{e}"
        );
    }
}
