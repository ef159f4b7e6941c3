//! The stochastic Cramér–Rao bound (Stoica & Nehorai, "Performance study of
//! conditional and unconditional direction-of-arrival estimation", IEEE Trans. ASSP
//! 38(10), 1990) for any geometry and source set, and the null-to-null beamwidth.
//! `rf-model` owns the implementation; it is re-exported here so direction-finding
//! users find it next to the estimators it bounds.

pub use rf_model::crb::{
    Beamwidth, CrbEntry, CrbError, null_to_null_beamwidth_deg, stochastic_crb,
};
