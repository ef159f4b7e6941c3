//! Formation metrics from a recorded run: every error on the simulated TRUE
//! state (not on any vehicle's GPS), from the truth the script sampled, the
//! companions' `frames.jsonl` and the setpoints the autopilots received.
//!
//! Pure: no sockets, no files except the readers at the end, so the numbers
//! can be checked on a hand-made trace.

use std::io::BufRead;
use std::path::{Path, PathBuf};

use nalgebra::{Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use rf_model::formation::{SlotHeading, unwrap_deg};

use super::spec::Preset;

/// The truth of every vehicle at one instant, world NED from home.
#[derive(Debug, Clone, PartialEq)]
pub struct TruthSample {
    pub t_s: f64,
    pub pos_ned_m: Vec<Vector3<f64>>,
    /// Heading, rad clockwise from north.
    pub yaw_rad: Vec<f64>,
}

/// What a follower is expected to do: whom it follows, where, and the code
/// its leader transmits.
#[derive(Debug, Clone, PartialEq)]
pub struct Expectation {
    pub leader: usize,
    /// Its place relative to the leader, m, leader heading frame FRD.
    pub offset_frd_m: Vector3<f64>,
    /// The leader's own code (what the follower should identify), `T.G`.
    pub leader_ifc: String,
}

/// Vehicle `vehicle`'s role from `t_s` on (`None`: it follows nobody).
#[derive(Debug, Clone, PartialEq)]
pub struct RoleChange {
    pub t_s: f64,
    pub vehicle: usize,
    pub expect: Option<Expectation>,
}

/// A time window in which a vehicle is not judged (after a role change, during
/// a leader loss and its recovery).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exclusion {
    pub vehicle: usize,
    pub from_s: f64,
    pub to_s: f64,
}

/// Everything the script recorded.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Trace {
    pub samples: Vec<TruthSample>,
    /// Role per vehicle at the start, then changes in time order.
    pub initial: Vec<Option<Expectation>>,
    pub changes: Vec<RoleChange>,
    pub exclusions: Vec<Exclusion>,
    /// Each vehicle's own code at the start, `T.G`.
    pub ifc: Vec<String>,
    /// The scenario's `slot_accel_mss`: how the slots turn round their leaders
    /// (0, the default: with the leader's heading at once).
    pub slot_accel_mss: f64,
}

/// One follower's formation-heading limiter while its role stays the same.
struct SlotTrack {
    leader: usize,
    offset_frd_m: Vector3<f64>,
    filter: SlotHeading,
    /// The leader's unwrapped heading at the last sample, deg, and that time, s.
    leader_deg: f64,
    t_s: f64,
}

impl Trace {
    /// Vehicle `v`'s role at time `t`.
    pub fn expectation(&self, v: usize, t: f64) -> Option<&Expectation> {
        let mut e = self.initial.get(v).and_then(Option::as_ref);
        for c in &self.changes {
            if c.t_s > t {
                break;
            }
            if c.vehicle == v {
                e = c.expect.as_ref();
            }
        }
        e
    }

    /// The formation frame's heading of every vehicle at every sample, rad
    /// (`[sample][vehicle]`; `None` while it follows nobody): its leader's true
    /// heading through the slot's limiter (rf_model::formation), the slot the
    /// companion flies. A new leader or offset starts the limiter afresh.
    pub fn formation_yaws(&self) -> Vec<Vec<Option<f64>>> {
        let n = self.initial.len();
        let mut tracks: Vec<Option<SlotTrack>> = (0..n).map(|_| None).collect();
        let mut out = Vec::with_capacity(self.samples.len());
        for s in &self.samples {
            let mut row = vec![None; n];
            for (v, track) in tracks.iter_mut().enumerate() {
                let Some(e) = self.expectation(v, s.t_s) else {
                    *track = None;
                    continue;
                };
                let Some(yaw_deg) = s.yaw_rad.get(e.leader).map(|y| y.to_degrees()) else {
                    continue;
                };
                let same = track
                    .as_ref()
                    .is_some_and(|t| t.leader == e.leader && t.offset_frd_m == e.offset_frd_m);
                if !same {
                    *track = Some(SlotTrack {
                        leader: e.leader,
                        offset_frd_m: e.offset_frd_m,
                        filter: SlotHeading::new(e.offset_frd_m.into(), self.slot_accel_mss),
                        leader_deg: yaw_deg,
                        t_s: s.t_s,
                    });
                }
                let Some(t) = track.as_mut() else { continue };
                let unwrapped = unwrap_deg(t.leader_deg, yaw_deg);
                let dt = s.t_s - t.t_s;
                let rate = if dt > 0.0 {
                    (unwrapped - t.leader_deg) / dt
                } else {
                    0.0
                };
                t.leader_deg = unwrapped;
                t.t_s = s.t_s;
                row[v] = Some(t.filter.step(unwrapped, rate, dt).0.to_radians());
            }
            out.push(row);
        }
        out
    }

    fn excluded(&self, v: usize, t: f64) -> bool {
        self.exclusions
            .iter()
            .any(|x| x.vehicle == v && t >= x.from_s && t < x.to_s)
    }

    /// Vehicle `v`'s true position at `t` (linear between samples; `None`
    /// outside the trace).
    pub fn pos_at(&self, v: usize, t: f64) -> Option<Vector3<f64>> {
        let s = &self.samples;
        let i = s.partition_point(|x| x.t_s <= t);
        if i == 0 || i > s.len() {
            return None;
        }
        let a = &s[i - 1];
        if i == s.len() {
            return (t - a.t_s < 1e-9).then(|| a.pos_ned_m[v]);
        }
        let b = &s[i];
        let f = (t - a.t_s) / (b.t_s - a.t_s);
        Some(a.pos_ned_m[v] + f * (b.pos_ned_m[v] - a.pos_ned_m[v]))
    }
}

/// One line of a companion's `frames.jsonl` (the fields the report uses).
#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct FrameRecord {
    pub t_s: f64,
    #[serde(default)]
    pub latency_us: Option<u64>,
    #[serde(default)]
    pub leader: Option<FrameLeader>,
    #[serde(default)]
    pub setpoint: Option<bool>,
}

#[derive(Debug, Clone, PartialEq, Deserialize)]
pub struct FrameLeader {
    /// Direction to the leader in NED (null until the attitude is known).
    #[serde(default)]
    pub az_ned_deg: Option<f64>,
    #[serde(default)]
    pub el_ned_deg: Option<f64>,
    pub ifc: String,
}

/// A telemetry file that cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum MetricsError {
    #[error("cannot read {path}: {source}")]
    Read {
        path: PathBuf,
        source: std::io::Error,
    },
    #[error("{path}:{line}: not a frame record: {message}")]
    Json {
        path: PathBuf,
        line: usize,
        message: String,
    },
}

/// Reads a companion's `frames.jsonl`; a missing file is no frames (the
/// companion may not have seen any).
pub fn read_frames_jsonl(path: &Path) -> Result<Vec<FrameRecord>, MetricsError> {
    let file = match std::fs::File::open(path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(Vec::new()),
        Err(source) => {
            return Err(MetricsError::Read {
                path: path.to_path_buf(),
                source,
            });
        }
    };
    let mut out = Vec::new();
    for (i, line) in std::io::BufReader::new(file).lines().enumerate() {
        let line = line.map_err(|source| MetricsError::Read {
            path: path.to_path_buf(),
            source,
        })?;
        if line.trim().is_empty() {
            continue;
        }
        match serde_json::from_str::<FrameRecord>(&line) {
            Ok(r) => out.push(r),
            // The last line of a killed process may be cut short.
            Err(e) if e.is_eof() => break,
            Err(e) => {
                return Err(MetricsError::Json {
                    path: path.to_path_buf(),
                    line: i + 1,
                    message: e.to_string(),
                });
            }
        }
    }
    Ok(out)
}

/// One vehicle's figures (see sitl-bridge/README.md "Scenario report").
/// `None` (JSON null): not applicable or nothing to measure (e.g. the swarm
/// leader's offset error, a DoA error without frames).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct VehicleMetrics {
    pub vehicle: usize,
    pub sysid: u8,
    pub ifc: String,
    /// The vehicle it followed at the end (index), if any.
    pub leader: Option<usize>,
    /// Truth samples judged (after settling, outside exclusions, following).
    pub samples: usize,
    pub rms_offset_error_m: Option<f64>,
    pub max_offset_error_m: Option<f64>,
    pub az_err_deg: Option<f64>,
    pub el_err_deg: Option<f64>,
    pub doa_err_deg: Option<f64>,
    pub leader_id_rate: Option<f64>,
    pub min_separation_m: Option<f64>,
    pub setpoint_rate_hz: Option<f64>,
    /// Array frames the companion processed in the judged time.
    pub frames: usize,
}

/// One companion's processing latency (frame decoded → setpoint written),
/// wall-clock microseconds: it depends on the machine, so the report keeps it
/// apart from the figures a lockstep run repeats.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Latency {
    pub vehicle: usize,
    pub latency_p50_us: Option<u64>,
    pub latency_p99_us: Option<u64>,
}

/// The offset error vector of follower `v` in a sample: true position minus
/// (leader true position + R(formation heading)·offset), the formation heading
/// from [`Trace::formation_yaws`] (rad).
pub fn offset_error(
    s: &TruthSample,
    v: usize,
    e: &Expectation,
    formation_yaw_rad: f64,
) -> Vector3<f64> {
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), formation_yaw_rad);
    s.pos_ned_m[v] - (s.pos_ned_m[e.leader] + rot * e.offset_frd_m)
}

/// The truth as CSV, one row per sample and vehicle: `t_s,vehicle,n_m,e_m,d_m,yaw_deg`
/// (true position NED from home and heading), then for a follower the leader it is
/// judged against and its offset error NED (`leader,err_n_m,err_e_m,err_d_m`; empty
/// for a vehicle that follows nobody at that time).
pub fn truth_csv(trace: &Trace) -> String {
    use std::fmt::Write as _;
    let mut out = String::from("t_s,vehicle,n_m,e_m,d_m,yaw_deg,leader,err_n_m,err_e_m,err_d_m\n");
    let formation = trace.formation_yaws();
    for (s, fy) in trace.samples.iter().zip(&formation) {
        for (v, p) in s.pos_ned_m.iter().enumerate() {
            let _ = write!(
                out,
                "{:.3},{v},{:.4},{:.4},{:.4},{:.2}",
                s.t_s,
                p.x,
                p.y,
                p.z,
                s.yaw_rad[v].to_degrees().rem_euclid(360.0)
            );
            match (trace.expectation(v, s.t_s), fy[v]) {
                (Some(e), Some(y)) => {
                    let d = offset_error(s, v, e, y);
                    let _ = writeln!(out, ",{},{:.4},{:.4},{:.4}", e.leader, d.x, d.y, d.z);
                }
                _ => out.push_str(",,,,\n"),
            }
        }
    }
    out
}

/// The true direction from follower `v` to its leader in the formation frame
/// (heading `formation_yaw_rad`), as the paper's preset angles (az, el) in degrees.
pub fn true_angles(
    s: &TruthSample,
    v: usize,
    e: &Expectation,
    formation_yaw_rad: f64,
) -> (f64, f64) {
    let rot = Rotation3::from_axis_angle(&Vector3::z_axis(), -formation_yaw_rad);
    let d = rot * (s.pos_ned_m[e.leader] - s.pos_ned_m[v]);
    let p = Preset::of_offset(&-d);
    (p.az_deg, p.el_deg)
}

fn wrap180(deg: f64) -> f64 {
    (deg + 180.0).rem_euclid(360.0) - 180.0
}

fn rms(xs: &[f64]) -> Option<f64> {
    (!xs.is_empty()).then(|| (xs.iter().map(|x| x * x).sum::<f64>() / xs.len() as f64).sqrt())
}

fn percentile(sorted: &[u64], p: f64) -> Option<u64> {
    if sorted.is_empty() {
        return None;
    }
    let i = ((p / 100.0) * (sorted.len() - 1) as f64).round() as usize;
    Some(sorted[i.min(sorted.len() - 1)])
}

fn unit_of(az_deg: f64, el_deg: f64) -> Vector3<f64> {
    let (az, el) = (az_deg.to_radians(), el_deg.to_radians());
    Vector3::new(el.cos() * az.cos(), el.cos() * az.sin(), -el.sin())
}

/// Inputs per vehicle besides the trace.
#[derive(Debug, Clone, Default)]
pub struct VehicleLogs {
    pub frames: Vec<FrameRecord>,
    /// Sim times at which SET_POSITION_TARGET_LOCAL_NED or _GLOBAL_INT reached the
    /// autopilot, s.
    pub setpoint_times_s: Vec<f64>,
}

/// Every vehicle's figures and latencies, judged from `settle_s` to the end
/// of the trace.
pub fn compute(
    trace: &Trace,
    logs: &[VehicleLogs],
    settle_s: f64,
) -> (Vec<VehicleMetrics>, Vec<Latency>) {
    let n = trace.initial.len();
    let dt = match trace.samples.as_slice() {
        [a, b, ..] => b.t_s - a.t_s,
        _ => 0.0,
    };
    let formation = trace.formation_yaws();
    (0..n)
        .map(|v| -> (VehicleMetrics, Latency) {
            let judged = |t: f64| t >= settle_s && !trace.excluded(v, t);
            let mut err = Vec::new();
            let mut az = Vec::new();
            let mut el = Vec::new();
            let mut min_sep = f64::INFINITY;
            let mut judged_samples = 0usize;
            for (s, fy) in trace.samples.iter().zip(&formation) {
                if !judged(s.t_s) {
                    continue;
                }
                judged_samples += 1;
                for (j, p) in s.pos_ned_m.iter().enumerate() {
                    if j != v {
                        min_sep = min_sep.min((p - s.pos_ned_m[v]).norm());
                    }
                }
                if let (Some(e), Some(y)) = (trace.expectation(v, s.t_s), fy[v]) {
                    err.push(offset_error(s, v, e, y).norm());
                    let (a, b) = true_angles(s, v, e, y);
                    let preset = Preset::of_offset(&e.offset_frd_m);
                    az.push(wrap180(a - preset.az_deg));
                    el.push(b - preset.el_deg);
                }
            }
            let following = !err.is_empty();
            let empty = VehicleLogs::default();
            let vlog = logs.get(v).unwrap_or(&empty);
            let mut doa = Vec::new();
            let mut frames = 0usize;
            let mut identified = 0usize;
            let mut lat: Vec<u64> = Vec::new();
            for f in &vlog.frames {
                if !judged(f.t_s) {
                    continue;
                }
                frames += 1;
                lat.extend(f.latency_us);
                let Some(e) = trace.expectation(v, f.t_s) else {
                    continue;
                };
                let Some(l) = &f.leader else { continue };
                if l.ifc != e.leader_ifc {
                    continue;
                }
                identified += 1;
                if let (Some(pf), Some(pl), Some(az), Some(el)) = (
                    trace.pos_at(v, f.t_s),
                    trace.pos_at(e.leader, f.t_s),
                    l.az_ned_deg,
                    l.el_ned_deg,
                ) {
                    let d = pl - pf;
                    if d.norm() > 1e-6 {
                        let c = (d.normalize().dot(&unit_of(az, el))).clamp(-1.0, 1.0);
                        doa.push(c.acos().to_degrees());
                    }
                }
            }
            lat.sort_unstable();
            let judged_s = judged_samples as f64 * dt;
            let sp = vlog.setpoint_times_s.iter().filter(|t| judged(**t)).count();
            let end_t = trace.samples.last().map_or(0.0, |s| s.t_s);
            let metrics = VehicleMetrics {
                vehicle: v,
                sysid: (v + 1) as u8,
                ifc: trace.ifc.get(v).cloned().unwrap_or_default(),
                leader: trace.expectation(v, end_t).map(|e| e.leader),
                samples: judged_samples,
                rms_offset_error_m: rms(&err),
                max_offset_error_m: err.iter().copied().reduce(f64::max),
                az_err_deg: rms(&az),
                el_err_deg: rms(&el),
                doa_err_deg: rms(&doa),
                leader_id_rate: (following && frames > 0)
                    .then(|| identified as f64 / frames as f64),
                min_separation_m: min_sep.is_finite().then_some(min_sep),
                setpoint_rate_hz: (following && judged_s > 0.0).then(|| sp as f64 / judged_s),
                frames,
            };
            let latency = Latency {
                vehicle: v,
                latency_p50_us: percentile(&lat, 50.0),
                latency_p99_us: percentile(&lat, 99.0),
            };
            (metrics, latency)
        })
        .unzip()
}

/// The closest two vehicles came in truth.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct ClosestPass {
    /// The pair (indices, lower first).
    pub vehicles: [usize; 2],
    /// When, s.
    pub t_s: f64,
    pub distance_m: f64,
}

/// One time a pair of vehicles came closer than the minimum separation: from the
/// first sample below it to the last, and how close.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NearMiss {
    pub vehicles: [usize; 2],
    pub from_s: f64,
    pub to_s: f64,
    /// The closest sample of this pass.
    pub t_s: f64,
    pub distance_m: f64,
}

/// Separation in truth over the whole flight (takeoff, role changes, leader
/// loss, failsafes and landing included: nothing is excluded).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Separation {
    pub min_separation_m: f64,
    /// `None` with fewer than two vehicles or no samples.
    pub closest: Option<ClosestPass>,
    /// Passes below `min_separation_m` (a pair below it in consecutive samples is
    /// one pass), in time order.
    pub near_misses: Vec<NearMiss>,
    /// Distinct pairs with at least one near miss.
    pub near_miss_pairs: usize,
    /// Samples × pairs below `min_separation_m`, and that as time, s.
    pub samples_below: usize,
    pub time_below_s: f64,
}

/// The swarm's true separation: the closest pass and every pass below
/// `min_separation_m`.
pub fn separation(trace: &Trace, min_separation_m: f64) -> Separation {
    let dt = match trace.samples.as_slice() {
        [a, b, ..] => b.t_s - a.t_s,
        _ => 0.0,
    };
    let mut closest: Option<ClosestPass> = None;
    let mut open: std::collections::BTreeMap<[usize; 2], NearMiss> = Default::default();
    let mut done = Vec::new();
    let mut samples_below = 0usize;
    for s in &trace.samples {
        let n = s.pos_ned_m.len();
        let mut below_now = std::collections::BTreeSet::new();
        for i in 0..n {
            for j in i + 1..n {
                let d = (s.pos_ned_m[i] - s.pos_ned_m[j]).norm();
                if !d.is_finite() {
                    continue;
                }
                if closest.is_none_or(|c| d < c.distance_m) {
                    closest = Some(ClosestPass {
                        vehicles: [i, j],
                        t_s: s.t_s,
                        distance_m: d,
                    });
                }
                if d < min_separation_m {
                    samples_below += 1;
                    below_now.insert([i, j]);
                    let m = open.entry([i, j]).or_insert(NearMiss {
                        vehicles: [i, j],
                        from_s: s.t_s,
                        to_s: s.t_s,
                        t_s: s.t_s,
                        distance_m: d,
                    });
                    m.to_s = s.t_s;
                    if d < m.distance_m {
                        m.distance_m = d;
                        m.t_s = s.t_s;
                    }
                }
            }
        }
        let ended: Vec<[usize; 2]> = open
            .keys()
            .filter(|k| !below_now.contains(*k))
            .copied()
            .collect();
        for k in ended {
            done.extend(open.remove(&k));
        }
    }
    done.extend(open.into_values());
    done.sort_by(|a, b| a.from_s.total_cmp(&b.from_s));
    let pairs: std::collections::BTreeSet<[usize; 2]> = done.iter().map(|m| m.vehicles).collect();
    Separation {
        min_separation_m,
        closest,
        near_miss_pairs: pairs.len(),
        near_misses: done,
        samples_below,
        time_below_s: samples_below as f64 * dt,
    }
}

/// The sim times of SET_POSITION_TARGET_LOCAL_NED and _GLOBAL_INT frames in a `.tlog`
/// (8-byte big-endian µs Unix time before each frame), relative to
/// `start_unix_s`, that vehicle `sysid`'s autopilot received (target it,
/// from another component).
pub fn setpoint_times_from_tlog(
    path: &Path,
    sysid: u8,
    start_unix_s: f64,
) -> Result<Vec<f64>, MetricsError> {
    use mavlink::dialects::ardupilotmega::MavMessage;
    let bytes = std::fs::read(path).map_err(|source| MetricsError::Read {
        path: path.to_path_buf(),
        source,
    })?;
    let mut out = Vec::new();
    let mut at = 0usize;
    while at + 8 < bytes.len() {
        let mut ts = [0u8; 8];
        ts.copy_from_slice(&bytes[at..at + 8]);
        let t_us = u64::from_be_bytes(ts);
        let f = &bytes[at + 8..];
        let len = match f {
            [0xFD, n, flags, ..] => 12 + usize::from(*n) + if flags & 1 == 1 { 13 } else { 0 },
            [0xFE, n, ..] => 8 + usize::from(*n),
            _ => break, // not a tlog we wrote: stop rather than guess
        };
        if len > f.len() {
            break;
        }
        let frame = &f[..len];
        // v2: msgid at bytes 7..10 (LE), compid at 6: SET_POSITION_TARGET_LOCAL_NED
        // (84) and _GLOBAL_INT (86), only frames from
        // another component than the autopilot are decoded.
        if frame[0] == 0xFD {
            let msgid = u32::from_le_bytes([frame[7], frame[8], frame[9], 0]);
            if (msgid == 84 || msgid == 86) && frame[6] != 1 {
                let mut dec = crate::net::frame::FrameDecoder::new();
                dec.push(frame);
                let target = match dec.next_frame().map(|fr| fr.message) {
                    Some(MavMessage::SET_POSITION_TARGET_GLOBAL_INT(d)) => Some(d.target_system),
                    Some(MavMessage::SET_POSITION_TARGET_LOCAL_NED(d)) => Some(d.target_system),
                    _ => None,
                };
                if target == Some(sysid) {
                    out.push(t_us as f64 * 1e-6 - start_unix_s);
                }
            }
        }
        at += 8 + len;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(t: f64, pos: &[[f64; 3]], yaw_deg: &[f64]) -> TruthSample {
        TruthSample {
            t_s: t,
            pos_ned_m: pos.iter().map(|p| Vector3::new(p[0], p[1], p[2])).collect(),
            yaw_rad: yaw_deg.iter().map(|y| y.to_radians()).collect(),
        }
    }

    fn expect(offset: [f64; 3]) -> Expectation {
        Expectation {
            leader: 0,
            offset_frd_m: Vector3::new(offset[0], offset[1], offset[2]),
            leader_ifc: "1.0".into(),
        }
    }

    #[test]
    fn offset_error_uses_the_leaders_true_heading() {
        // Leader heading east (90°): "2 m behind" is 2 m west.
        let s = sample(0.0, &[[0.0, 0.0, -10.0], [0.0, -2.0, -10.0]], &[90.0, 90.0]);
        let e = expect([-2.0, 0.0, 0.0]);
        assert!(offset_error(&s, 1, &e, s.yaw_rad[0]).norm() < 1e-9);
        let (az, el) = true_angles(&s, 1, &e, s.yaw_rad[0]);
        assert!(az.abs() < 1e-9 && el.abs() < 1e-9, "{az} {el}");
        // 0.5 m north of its place (to the leader's left): error 0.5 m, the
        // leader seen 14° right of its heading.
        let s = sample(0.0, &[[0.0, 0.0, -10.0], [0.5, -2.0, -10.0]], &[90.0, 90.0]);
        assert!((offset_error(&s, 1, &e, s.yaw_rad[0]).norm() - 0.5).abs() < 1e-9);
        let (az, _) = true_angles(&s, 1, &e, s.yaw_rad[0]);
        assert!((az - 0.5f64.atan2(2.0).to_degrees()).abs() < 1e-9, "{az}");
    }

    #[test]
    fn truth_csv_has_a_row_per_vehicle_and_the_followers_error() {
        // Leader heading east, its follower 0.5 m north of its place 2 m behind.
        let trace = Trace {
            samples: vec![sample(
                1.5,
                &[[0.0, 0.0, -10.0], [0.5, -2.0, -10.0]],
                &[90.0, 90.0],
            )],
            initial: vec![None, Some(expect([-2.0, 0.0, 0.0]))],
            changes: Vec::new(),
            exclusions: Vec::new(),
            ifc: vec!["1.0".into(), "2.1".into()],
            slot_accel_mss: 0.0,
        };
        let csv = truth_csv(&trace);
        let rows: Vec<&str> = csv.lines().collect();
        assert_eq!(
            rows,
            [
                "t_s,vehicle,n_m,e_m,d_m,yaw_deg,leader,err_n_m,err_e_m,err_d_m",
                "1.500,0,0.0000,0.0000,-10.0000,90.00,,,,",
                "1.500,1,0.5000,-2.0000,-10.0000,90.00,0,0.5000,0.0000,0.0000",
            ]
        );
    }

    #[test]
    fn figures_over_the_judged_window_only() {
        // Follower exactly in place except 1 m off for t < 10 s (settling).
        let samples: Vec<TruthSample> = (0..200)
            .map(|k| {
                let t = k as f64 * 0.1;
                let off = if t < 10.0 {
                    1.0
                } else {
                    0.3 * if k % 2 == 0 { 1.0 } else { -1.0 }
                };
                sample(
                    t,
                    &[[t, 0.0, -10.0], [t - 2.0, 2.0 + off, -10.0]],
                    &[0.0, 0.0],
                )
            })
            .collect();
        let trace = Trace {
            samples,
            initial: vec![None, Some(expect([-2.0, 2.0, 0.0]))],
            changes: vec![],
            exclusions: vec![],
            ifc: vec!["1.0".into(), "2.1".into()],
            slot_accel_mss: 0.0,
        };
        // Frames: DoA exactly true, one frame names the wrong leader.
        let frames: Vec<FrameRecord> = (100..200)
            .map(|k| {
                let t = k as f64 * 0.1;
                let pf = trace.pos_at(1, t).unwrap();
                let pl = trace.pos_at(0, t).unwrap();
                let d = pl - pf;
                let az = d.y.atan2(d.x).to_degrees();
                FrameRecord {
                    t_s: t,
                    latency_us: Some(k as u64),
                    leader: Some(FrameLeader {
                        az_ned_deg: Some(az),
                        el_ned_deg: Some(0.0),
                        ifc: if k == 150 { "2.2".into() } else { "1.0".into() },
                    }),
                    setpoint: Some(true),
                }
            })
            .collect();
        let logs = vec![
            VehicleLogs::default(),
            VehicleLogs {
                frames,
                setpoint_times_s: (0..400).map(|k| k as f64 * 0.05).collect(),
            },
        ];
        let (m, lat) = compute(&trace, &logs, 10.0);
        let f = &m[1];
        assert_eq!(f.samples, 100);
        assert!((f.rms_offset_error_m.unwrap() - 0.3).abs() < 1e-9, "{f:?}");
        assert!((f.max_offset_error_m.unwrap() - 0.3).abs() < 1e-9);
        assert!(f.doa_err_deg.unwrap() < 1e-6);
        assert!((f.leader_id_rate.unwrap() - 0.99).abs() < 1e-9);
        assert!((f.setpoint_rate_hz.unwrap() - 20.0).abs() < 0.5, "{f:?}");
        assert_eq!(lat[1].latency_p50_us, Some(150));
        assert_eq!(lat[1].latency_p99_us, Some(198));
        assert!(
            m[0].rms_offset_error_m.is_none(),
            "the leader has no offset"
        );
        let sep = m[0].min_separation_m.unwrap();
        assert!((sep - (4.0f64 + 1.7 * 1.7).sqrt()).abs() < 1e-9, "{sep}");
    }

    #[test]
    fn the_closest_pass_and_each_near_miss_are_found() {
        // Three vehicles; 1 passes 2 twice below 1.5 m (0.5 m, then 1.2 m), 0
        // stays clear; min 1.5 m, samples at 0.1 s.
        let d12 = |k: usize| match k {
            10..=14 => [3.0, 2.0, 1.0, 0.5, 1.4][k - 10],
            30..=31 => 1.2,
            _ => 4.0,
        };
        let samples: Vec<TruthSample> = (0..50)
            .map(|k| {
                sample(
                    k as f64 * 0.1,
                    &[[-10.0, 0.0, -5.0], [0.0, 0.0, -5.0], [0.0, d12(k), -5.0]],
                    &[0.0, 0.0, 0.0],
                )
            })
            .collect();
        let trace = Trace {
            samples,
            initial: vec![None; 3],
            ..Trace::default()
        };
        let sep = separation(&trace, 1.5);
        let c = sep.closest.expect("three vehicles");
        assert_eq!(c.vehicles, [1, 2]);
        assert!(
            (c.t_s - 1.3).abs() < 1e-9 && (c.distance_m - 0.5).abs() < 1e-9,
            "{c:?}"
        );
        assert_eq!(sep.near_misses.len(), 2, "{:?}", sep.near_misses);
        let (a, b) = (sep.near_misses[0], sep.near_misses[1]);
        assert!(
            (a.from_s - 1.2).abs() < 1e-9 && (a.to_s - 1.4).abs() < 1e-9,
            "{a:?}"
        );
        assert!((a.distance_m - 0.5).abs() < 1e-9);
        assert!(
            (b.from_s - 3.0).abs() < 1e-9 && (b.to_s - 3.1).abs() < 1e-9,
            "{b:?}"
        );
        assert_eq!(sep.near_miss_pairs, 1);
        assert_eq!(sep.samples_below, 5);
        assert!((sep.time_below_s - 0.5).abs() < 1e-9);
        // Nothing below a smaller minimum: the closest pass is still reported.
        let sep = separation(&trace, 0.4);
        assert!(sep.near_misses.is_empty() && sep.near_miss_pairs == 0);
        assert!((sep.closest.unwrap().distance_m - 0.5).abs() < 1e-9);
    }

    #[test]
    fn the_slot_is_judged_where_the_formation_heading_has_carried_it() {
        // The leader turns 180° between two samples; the follower stays put at
        // the slot (−2, 2) it held. Judged on the leader's heading at once, it
        // is 2·|offset| off; judged on the limited slot (1 m/s²), it is still
        // near its slot, which then swings round in about 7 s.
        let samples: Vec<TruthSample> = (0..400)
            .map(|k| {
                let yaw = if k == 0 { 0.0 } else { 180.0 };
                sample(k as f64 * 0.05, &[[0.0; 3], [-2.0, 2.0, 0.0]], &[yaw, 0.0])
            })
            .collect();
        let mut trace = Trace {
            samples,
            initial: vec![None, Some(expect([-2.0, 2.0, 0.0]))],
            ..Trace::default()
        };
        let err_at = |trace: &Trace, k: usize| {
            let fy = trace.formation_yaws();
            let e = trace.expectation(1, trace.samples[k].t_s).unwrap().clone();
            offset_error(&trace.samples[k], 1, &e, fy[k][1].unwrap()).norm()
        };
        assert!((err_at(&trace, 1) - 2.0 * 8f64.sqrt()).abs() < 1e-9);
        trace.slot_accel_mss = 1.0;
        assert!(err_at(&trace, 1) < 0.01, "{}", err_at(&trace, 1));
        assert!(err_at(&trace, 40) > 1.0, "swinging round after 2 s");
        assert!(
            (err_at(&trace, 399) - 2.0 * 8f64.sqrt()).abs() < 0.01,
            "settled on the leader's heading"
        );
        // The leader turned clockwise the short way (0 → 180 is ambiguous; the
        // unwrap takes +180): the slot went round through the leader's left.
        let fy = trace.formation_yaws();
        assert!(fy[40][1].unwrap() > 0.0);
    }

    #[test]
    fn a_role_change_moves_the_expectation() {
        let mut trace = Trace {
            initial: vec![None, Some(expect([-2.0, 0.0, 0.0]))],
            ..Trace::default()
        };
        trace.changes.push(RoleChange {
            t_s: 5.0,
            vehicle: 1,
            expect: Some(expect([-4.0, 0.0, 0.0])),
        });
        assert_eq!(trace.expectation(1, 4.9).unwrap().offset_frd_m.x, -2.0);
        assert_eq!(trace.expectation(1, 5.0).unwrap().offset_frd_m.x, -4.0);
    }

    #[test]
    fn both_setpoint_messages_count_from_the_tlog() {
        use crate::net::frame::encode_v2;
        use crate::net::tlog::TlogWriter;
        use mavlink::MavHeader;
        use mavlink::dialects::ardupilotmega as ap;
        let dir = std::env::temp_dir().join(format!("tlog-sp-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("vehicle1.tlog");
        let companion = MavHeader {
            system_id: 1,
            component_id: 191,
            sequence: 0,
        };
        let mut w = TlogWriter::create(&path).unwrap();
        let local =
            ap::MavMessage::SET_POSITION_TARGET_LOCAL_NED(ap::SET_POSITION_TARGET_LOCAL_NED_DATA {
                target_system: 1,
                ..Default::default()
            });
        let global = ap::MavMessage::SET_POSITION_TARGET_GLOBAL_INT(
            ap::SET_POSITION_TARGET_GLOBAL_INT_DATA {
                target_system: 1,
                ..Default::default()
            },
        );
        let other =
            ap::MavMessage::SET_POSITION_TARGET_LOCAL_NED(ap::SET_POSITION_TARGET_LOCAL_NED_DATA {
                target_system: 2,
                ..Default::default()
            });
        w.write_frame(100_000_000, &encode_v2(companion, &local))
            .unwrap();
        w.write_frame(100_050_000, &encode_v2(companion, &global))
            .unwrap();
        w.write_frame(100_100_000, &encode_v2(companion, &other))
            .unwrap();
        w.flush().unwrap();
        drop(w);
        let t = setpoint_times_from_tlog(&path, 1, 99.0).unwrap();
        let _ = std::fs::remove_dir_all(&dir);
        assert_eq!(t.len(), 2, "{t:?}");
        assert!(
            (t[0] - 1.0).abs() < 1e-9 && (t[1] - 1.05).abs() < 1e-9,
            "{t:?}"
        );
    }
}
