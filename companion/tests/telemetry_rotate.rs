//! A restarted companion never truncates frames.jsonl (issue 12 §6): the earlier
//! run's file is kept as frames.jsonl.N and the new run writes a fresh one.

use companion::app::telemetry::Telemetry;

#[test]
fn an_earlier_runs_frames_are_kept_under_the_next_free_number() {
    let d = std::env::temp_dir().join(format!("companion-telemetry-rotate-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).expect("dir");
    let frames = d.join("frames.jsonl");
    std::fs::write(&frames, "{\"run\":1}\n").expect("write");
    drop(Telemetry::create(&d, 1e9).expect("create"));
    assert_eq!(
        std::fs::read_to_string(d.join("frames.jsonl.1")).expect("kept"),
        "{\"run\":1}\n"
    );
    assert_eq!(std::fs::read_to_string(&frames).expect("new"), "");

    // An empty file from a run that processed nothing is not kept.
    drop(Telemetry::create(&d, 1e9).expect("create"));
    assert!(!d.join("frames.jsonl.2").exists());

    std::fs::write(&frames, "{\"run\":3}\n").expect("write");
    drop(Telemetry::create(&d, 1e9).expect("create"));
    assert_eq!(
        std::fs::read_to_string(d.join("frames.jsonl.2")).expect("kept"),
        "{\"run\":3}\n"
    );
    assert_eq!(
        std::fs::read_to_string(d.join("frames.jsonl.1")).expect("still there"),
        "{\"run\":1}\n"
    );
    let _ = std::fs::remove_dir_all(&d);
}
