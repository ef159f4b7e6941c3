//! A SigMF recording (rf_model::sigmf): metadata text and data bytes, split at a
//! position the first two bytes give. The metadata is parsed and checked against
//! the data's length; a recording that passes is written to a temporary directory
//! and read back block by block with SigmfReader. No panic; whatever is refused is
//! refused with an error; whatever is accepted reads back exactly.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rf_model::sigmf::{SigmfReader, parse_meta};

fuzz_target!(|data: &[u8]| {
    if data.len() < 2 {
        return;
    }
    let split = usize::from(u16::from_le_bytes([data[0], data[1]])).min(data.len() - 2);
    let (meta, bytes) = data[2..].split_at(split);
    let Ok(text) = std::str::from_utf8(meta) else {
        return;
    };
    let Ok(m) = parse_meta(text, "fuzz.sigmf-meta") else {
        return;
    };
    let Ok(n) = m.snapshots_in(bytes.len() as u64, "fuzz.sigmf-data") else {
        return;
    };
    if m.check_extent(n, "fuzz.sigmf-meta").is_err() {
        return;
    }
    let _ = m.array_geometry("fuzz.sigmf-meta");
    let _ = m.freq_at(n / 2);
    // Accepted: write it and read it back through the files.
    let dir = std::env::temp_dir().join(format!("sigmf-fuzz-{}", std::process::id()));
    std::fs::create_dir_all(&dir).expect("temp dir");
    let base = dir.join("rec");
    std::fs::write(base.with_extension("sigmf-meta"), text).expect("write meta");
    std::fs::write(base.with_extension("sigmf-data"), bytes).expect("write data");
    let mut r = SigmfReader::open(&base)
        .expect("a recording parse_meta and check_extent accept opens")
        .allow_non_finite();
    assert_eq!(r.num_snapshots(), n);
    let block = 1 + usize::from(data[0] % 7);
    let mut read = 0u64;
    while let Some(b) = r.read_block(block).expect("reading an accepted recording") {
        assert_eq!(b.nrows(), m.num_channels);
        read += b.ncols() as u64;
    }
    assert_eq!(read, n);
    r.seek(n / 3).expect("seek");
    assert_eq!(r.position(), n / 3);
});
