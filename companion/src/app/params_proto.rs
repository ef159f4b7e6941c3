//! The MAVLink parameter protocol for the companion's own parameters (component
//! 191): PARAM_REQUEST_LIST (answered paced), PARAM_REQUEST_READ by name or index,
//! PARAM_SET with the table's checks → PARAM_VALUE echo. A refused set is answered
//! with the current value and a STATUSTEXT saying why, as ArduPilot does.

use std::collections::VecDeque;

use mavlink::dialects::ardupilotmega::{
    MavMessage, MavSeverity, PARAM_VALUE_DATA, STATUSTEXT_DATA,
};

use crate::params::{ParamError, Params};

/// PARAM_VALUEs sent per poll while a list is going out (polls come every frame or
/// 10 ms tick, so a list of 16 takes a few frames).
pub const LIST_PER_POLL: usize = 4;

/// Where a request came from (and where its answer goes).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Via {
    /// The autopilot link (a GCS through the autopilot's routing).
    Autopilot,
    /// The radio.
    Radio,
}

impl Via {
    pub fn name(self) -> &'static str {
        match self {
            Via::Autopilot => "autopilot",
            Via::Radio => "radio",
        }
    }
}

/// Where one answer goes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Dest {
    /// Back on the link the request came in on.
    Back,
    /// On every link (a changed value: every GCS should learn it).
    All,
}

/// What handling one request produced.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Replies {
    pub messages: Vec<(Dest, MavMessage)>,
    /// A parameter changed: (name, new value).
    pub changed: Option<(&'static str, f32)>,
    /// A set was refused: why.
    pub refused: Option<String>,
}

/// The parameter server.
#[derive(Debug, Clone)]
pub struct ParamServer {
    sysid: u8,
    compid: u8,
    /// (link, next index) of lists being sent.
    /// Lists report current values as they go out, as ArduPilot's do.
    lists: VecDeque<(Via, usize)>,
}

fn value_msg(params: &Params, index: usize) -> Option<PARAM_VALUE_DATA> {
    let (spec, value) = params.by_index(index)?;
    Some(PARAM_VALUE_DATA {
        param_value: value,
        param_count: params.count() as u16,
        param_index: index as u16,
        param_id: spec.name.into(),
        param_type: spec.param_type,
    })
}

fn statustext(severity: MavSeverity, text: &str) -> MavMessage {
    // STATUSTEXT holds 50 characters; cut at a character boundary.
    let mut t = String::new();
    for c in text.chars() {
        if t.len() + c.len_utf8() > 50 {
            break;
        }
        t.push(c);
    }
    MavMessage::STATUSTEXT(STATUSTEXT_DATA {
        severity,
        text: t.as_str().into(),
    })
}

/// FOLL_SYSID may not name this vehicle's own system id: its companion would take
/// its own ATCC for the leader's (every ArduCopter SITL defaults to SYSID_THISMAV 1).
pub fn own_sysid_as_leader(name: &str, value: f32, own_sysid: u8) -> Option<ParamError> {
    (name == "FOLL_SYSID" && value == f32::from(own_sysid)).then(|| ParamError::Invalid {
        name: "FOLL_SYSID",
        value,
        reason: "that is this vehicle's own system id; give the leader's vehicle its own SYSID_THISMAV (ArduCopter SITL defaults to 1 on every instance)".into(),
    })
}

impl ParamServer {
    pub fn new(sysid: u8, compid: u8) -> Self {
        Self {
            sysid,
            compid,
            lists: VecDeque::new(),
        }
    }

    fn for_me(&self, target_system: u8, target_component: u8, list: bool) -> bool {
        target_system == self.sysid
            && (target_component == self.compid || (list && target_component == 0))
    }

    /// Handle one message; `None` when it is not a parameter request for us.
    pub fn handle(&mut self, msg: &MavMessage, params: &mut Params, via: Via) -> Option<Replies> {
        let mut r = Replies::default();
        match msg {
            MavMessage::PARAM_REQUEST_LIST(m)
                if self.for_me(m.target_system, m.target_component, true) =>
            {
                self.lists.retain(|(v, _)| *v != via);
                self.lists.push_back((via, 0));
            }
            MavMessage::PARAM_REQUEST_READ(m)
                if self.for_me(m.target_system, m.target_component, false) =>
            {
                let index = if m.param_index >= 0 {
                    Some(m.param_index as usize)
                } else {
                    m.param_id.to_str().ok().and_then(Params::index_of)
                };
                match index.and_then(|i| value_msg(params, i)) {
                    Some(v) => r.messages.push((Dest::Back, MavMessage::PARAM_VALUE(v))),
                    None => r.messages.push((
                        Dest::Back,
                        statustext(
                            MavSeverity::MAV_SEVERITY_WARNING,
                            &format!("Unknown parameter {}", m.param_id.to_str().unwrap_or("?")),
                        ),
                    )),
                }
            }
            MavMessage::PARAM_SET(m) if self.for_me(m.target_system, m.target_component, false) => {
                let name = m.param_id.to_str().unwrap_or("").to_string();
                let result = match own_sysid_as_leader(&name, m.param_value, self.sysid) {
                    Some(e) => Err(e),
                    None => params.set(&name, m.param_value),
                };
                match result {
                    Ok(change) => {
                        if let Some(v) = value_msg(params, change.index) {
                            r.messages.push((Dest::All, MavMessage::PARAM_VALUE(v)));
                        }
                        if change.changed() {
                            r.changed = Some((change.name, change.new));
                        }
                    }
                    Err(e) => {
                        let why = e.to_string();
                        // The current value, so the GCS shows what is in force.
                        if let Some(v) = Params::index_of(&name).and_then(|i| value_msg(params, i))
                        {
                            r.messages.push((Dest::Back, MavMessage::PARAM_VALUE(v)));
                        }
                        r.messages.push((
                            Dest::Back,
                            statustext(MavSeverity::MAV_SEVERITY_WARNING, &why),
                        ));
                        r.refused = Some(why);
                    }
                }
            }
            _ => return None,
        }
        Some(r)
    }

    /// The next paced PARAM_VALUEs of lists in progress.
    pub fn poll_with(&mut self, params: &Params) -> Vec<(Via, MavMessage)> {
        let mut out = Vec::new();
        let mut budget = LIST_PER_POLL;
        while budget > 0 {
            let Some((via, next)) = self.lists.front_mut() else {
                break;
            };
            match value_msg(params, *next) {
                Some(v) => {
                    out.push((*via, MavMessage::PARAM_VALUE(v)));
                    *next += 1;
                    budget -= 1;
                }
                None => {
                    self.lists.pop_front();
                }
            }
        }
        out
    }

    /// Lists in progress.
    pub fn listing(&self) -> usize {
        self.lists.len()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::ardupilotmega::{
        MavParamType, PARAM_REQUEST_LIST_DATA, PARAM_REQUEST_READ_DATA, PARAM_SET_DATA,
    };

    fn set(name: &str, value: f32) -> MavMessage {
        MavMessage::PARAM_SET(PARAM_SET_DATA {
            param_value: value,
            target_system: 2,
            target_component: 191,
            param_id: name.into(),
            param_type: MavParamType::MAV_PARAM_TYPE_REAL32,
        })
    }

    #[test]
    fn a_set_in_range_is_applied_and_echoed_everywhere() {
        let mut s = ParamServer::new(2, 191);
        let mut p = Params::default();
        let r = s.handle(&set("IFC_TG", 302.0), &mut p, Via::Radio).unwrap();
        assert_eq!(p.get("IFC_TG"), Some(302.0));
        assert_eq!(r.changed, Some(("IFC_TG", 302.0)));
        let [(Dest::All, MavMessage::PARAM_VALUE(v))] = &r.messages[..] else {
            panic!("{:?}", r.messages)
        };
        assert_eq!(
            (v.param_id.to_str().unwrap(), v.param_value),
            ("IFC_TG", 302.0)
        );
        assert_eq!(usize::from(v.param_count), p.count());
    }

    #[test]
    fn a_refused_set_answers_the_current_value_and_why() {
        let mut s = ParamServer::new(2, 191);
        let mut p = Params::default();
        let before = p.get("FOLL_SP_RATE").unwrap();
        let r = s
            .handle(&set("FOLL_SP_RATE", 5000.0), &mut p, Via::Autopilot)
            .unwrap();
        assert_eq!(p.get("FOLL_SP_RATE"), Some(before));
        assert!(r.changed.is_none());
        assert!(
            r.refused
                .as_deref()
                .is_some_and(|w| w.contains("out of range")),
            "{:?}",
            r.refused
        );
        assert!(
            matches!(&r.messages[0], (Dest::Back, MavMessage::PARAM_VALUE(v)) if v.param_value == before)
        );
        let (_, MavMessage::STATUSTEXT(t)) = &r.messages[1] else {
            panic!()
        };
        assert!(
            t.text.to_str().unwrap().starts_with("FOLL_SP_RATE = 5000"),
            "{:?}",
            t.text.to_str()
        );
        // Unknown names: no value to answer with, only the reason.
        let r = s
            .handle(&set("NO_SUCH", 1.0), &mut p, Via::Autopilot)
            .unwrap();
        assert!(matches!(
            &r.messages[..],
            [(Dest::Back, MavMessage::STATUSTEXT(_))]
        ));
    }

    #[test]
    fn the_leader_sysid_cannot_be_our_own() {
        let mut s = ParamServer::new(2, 191);
        let mut p = Params::default();
        let r = s
            .handle(&set("FOLL_SYSID", 2.0), &mut p, Via::Radio)
            .unwrap();
        assert_eq!(p.get("FOLL_SYSID"), Some(0.0));
        assert!(r.changed.is_none());
        let why = r.refused.expect("refused");
        assert!(why.contains("own system id"), "{why}");
        assert!(matches!(
            &r.messages[1],
            (Dest::Back, MavMessage::STATUSTEXT(_))
        ));
        let r = s
            .handle(&set("FOLL_SYSID", 1.0), &mut p, Via::Radio)
            .unwrap();
        assert_eq!(r.changed, Some(("FOLL_SYSID", 1.0)));
    }

    #[test]
    fn requests_for_other_systems_or_components_are_not_ours() {
        let mut s = ParamServer::new(2, 191);
        let mut p = Params::default();
        let mut m = set("IFC_TG", 302.0);
        if let MavMessage::PARAM_SET(d) = &mut m {
            d.target_component = 1;
        }
        assert!(s.handle(&m, &mut p, Via::Radio).is_none());
        assert_eq!(p.get("IFC_TG"), Some(100.0));
    }

    #[test]
    fn a_list_goes_out_paced_and_whole_and_reads_work_by_name_and_index() {
        let mut s = ParamServer::new(2, 191);
        let mut p = Params::default();
        let list = MavMessage::PARAM_REQUEST_LIST(PARAM_REQUEST_LIST_DATA {
            target_system: 2,
            target_component: 0,
        });
        s.handle(&list, &mut p, Via::Radio).unwrap();
        let mut got = Vec::new();
        for _ in 0..100 {
            let batch = s.poll_with(&p);
            assert!(batch.len() <= LIST_PER_POLL);
            got.extend(batch);
        }
        assert_eq!(got.len(), p.count());
        assert!(
            got.iter()
                .enumerate()
                .all(|(i, (via, m))| *via == Via::Radio
                    && matches!(m, MavMessage::PARAM_VALUE(v) if usize::from(v.param_index) == i))
        );
        let read = |id: &str, index: i16| {
            MavMessage::PARAM_REQUEST_READ(PARAM_REQUEST_READ_DATA {
                param_index: index,
                target_system: 2,
                target_component: 191,
                param_id: id.into(),
            })
        };
        let r = s
            .handle(&read("BCN_POWER", -1), &mut p, Via::Radio)
            .unwrap();
        assert!(
            matches!(&r.messages[0], (Dest::Back, MavMessage::PARAM_VALUE(v)) if v.param_id.to_str().unwrap() == "BCN_POWER")
        );
        let r = s.handle(&read("", 0), &mut p, Via::Radio).unwrap();
        assert!(
            matches!(&r.messages[0], (Dest::Back, MavMessage::PARAM_VALUE(v)) if v.param_index == 0)
        );
    }
}
