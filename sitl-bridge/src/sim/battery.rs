//! A simple battery for BATTERY_STATUS and SYS_STATUS.
//!
//! Electrical power is the rotors' ideal induced power `Σ T^1.5 / √(2ρA)` (momentum
//! theory, disc area A from the propeller diameter) divided by the airframe's overall
//! efficiency, plus a constant avionics current. The open-circuit voltage falls
//! linearly with the charge used from `cells × cell_full_v` to `cells × cell_empty_v`;
//! the terminal voltage is that less `I·R`.

use super::airframe::{Airframe, BatterySpec};

/// Sea-level air density, kg/m³.
pub const AIR_DENSITY_KGPM3: f64 = 1.225;

/// Battery state.
#[derive(Debug, Clone, PartialEq)]
pub struct Battery {
    spec: BatterySpec,
    induced_k: f64,
    /// Charge used, mAh.
    pub consumed_mah: f64,
    /// Energy used, J.
    pub consumed_j: f64,
    /// Current drawn over the last step, A.
    pub current_a: f64,
    /// Terminal voltage, V.
    pub voltage_v: f64,
}

impl Battery {
    /// A full battery for `af`.
    pub fn new(af: &Airframe) -> Self {
        let area = std::f64::consts::PI * (af.prop_diameter_m / 2.0).powi(2);
        let spec = af.battery.clone();
        Self {
            induced_k: 1.0 / (2.0 * AIR_DENSITY_KGPM3 * area).sqrt() / spec.power_efficiency,
            voltage_v: spec.cells as f64 * spec.cell_full_v,
            spec,
            consumed_mah: 0.0,
            consumed_j: 0.0,
            current_a: 0.0,
        }
    }

    /// Charge left, 0..1.
    pub fn remaining_fraction(&self) -> f64 {
        (1.0 - self.consumed_mah / self.spec.capacity_mah).clamp(0.0, 1.0)
    }

    /// Open-circuit voltage, V.
    pub fn open_circuit_v(&self) -> f64 {
        let s = &self.spec;
        s.cells as f64
            * (s.cell_empty_v + (s.cell_full_v - s.cell_empty_v) * self.remaining_fraction())
    }

    /// Cells in series.
    pub fn cells(&self) -> u32 {
        self.spec.cells
    }

    /// Draw power for `dt_s` with these motor thrusts.
    pub fn step(&mut self, dt_s: f64, motor_thrust_n: &[f64; 4]) {
        let p_rotor: f64 = motor_thrust_n
            .iter()
            .map(|t| {
                let t = t.max(0.0);
                t * t.sqrt()
            })
            .sum::<f64>()
            * self.induced_k;
        let v_oc = self.open_circuit_v();
        let i = p_rotor / v_oc + self.spec.avionics_current_a;
        self.current_a = i;
        self.voltage_v = v_oc - i * self.spec.internal_resistance_ohm;
        self.consumed_mah += i * dt_s / 3.6;
        self.consumed_j += i * self.voltage_v * dt_s;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hover_current_and_endurance_are_plausible() {
        let af = Airframe::from_file(format!(
            "{}/../config/airframes/default.toml",
            env!("CARGO_MANIFEST_DIR")
        ))
        .unwrap();
        let mut b = Battery::new(&af);
        let t = af.mass_kg * crate::sim::GRAVITY_MSS / 4.0;
        for _ in 0..60 {
            b.step(1.0, &[t; 4]);
        }
        // A 1.5 kg, 10-inch quad hovers on roughly 8–15 A at 4S.
        assert!((8.0..15.0).contains(&b.current_a), "{} A", b.current_a);
        let endurance_min = af.battery.capacity_mah / 1000.0 / b.current_a * 60.0;
        assert!((15.0..40.0).contains(&endurance_min), "{endurance_min} min");
        assert!(
            b.voltage_v < 16.8 && b.voltage_v > 14.0,
            "{} V",
            b.voltage_v
        );
        assert!(b.remaining_fraction() < 1.0);
    }
}
