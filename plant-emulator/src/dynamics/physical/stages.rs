//! The RK4 stages of the physical plant, monomorphised per model variant: the exogenous
//! inputs at each stage time, the derivatives, and the sub-step and period bookkeeping.

use super::*;

impl PhysicalModel {
    /// The sum of the steps and pulses of Td at `t`, from `side`.
    #[inline(always)]
    pub(in crate::dynamics) fn td_windows_nm(&self, t_s: f64, side: Side, tol_s: f64) -> f64 {
        let mut td_nm = 0.0;
        for w in &self.td_windows {
            td_nm += if in_window(t_s, w.start_s, w.end_s, side, tol_s) {
                w.torque_nm
            } else {
                0.0
            };
        }
        td_nm
    }

    /// The sum of the sines of Td (the oscillators must be at the stage time).
    #[inline(always)]
    pub(in crate::dynamics) fn td_sines_nm(&self) -> f64 {
        let mut td_nm = 0.0;
        for d in &self.td_sines {
            td_nm += d.amplitude_nm * d.osc.sin;
        }
        td_nm
    }

    /// The sum of the steps and pulses of Td if it is the same at every stage time of the
    /// period `[t_first, t_last]` (no window edge within a sub-step of it), else `None`.
    pub(in crate::dynamics) fn td_windows_constant_nm(
        &self,
        t_first_s: f64,
        t_last_s: f64,
        g: &Grid,
    ) -> Option<f64> {
        let away = |e: f64| e < t_first_s - g.h_s || e > t_last_s + g.h_s;
        if self
            .td_windows
            .iter()
            .all(|w| away(w.start_s) && (w.end_s == f64::INFINITY || away(w.end_s)))
        {
            Some(self.td_windows_nm(t_first_s, Side::Right, g.tol_s))
        } else {
            None
        }
    }

    /// The inputs at a stage time with the given Td (the oscillators must be at that time):
    /// `w_b = W sin(2 pi f t)`, `w_b' = 2 pi f W cos(2 pi f t)`, `a_b = a sin(2 pi f t)`.
    #[inline(always)]
    pub(in crate::dynamics) fn exo_with_td(&self, td_nm: f64) -> PhysExo {
        let mut e = PhysExo {
            td_nm,
            ..PhysExo::default()
        };
        if let Some(b) = &self.base {
            e.w_base_rad_s = b.rate_amplitude_rad_s * b.osc.sin;
            e.wdot_base_rad_s2 = b.rate_amplitude_rad_s * b.osc.omega_rad_s * b.osc.cos;
            e.a_base_m_s2 = b.accel_amplitude_m_s2 * b.osc.sin;
        }
        e
    }

    /// The inputs at `t` (the oscillators must be at `t`; steps and pulses from `side`):
    /// `Td = (sum of steps and pulses) + (sum of sines)`, and the base motion.
    #[inline(always)]
    pub(in crate::dynamics) fn exo(&self, t_s: f64, side: Side, tol_s: f64) -> PhysExo {
        self.exo_with_td(self.td_windows_nm(t_s, side, tol_s) + self.td_sines_nm())
    }

    /// The torque the friction must supply to hold the relative rate constant:
    /// `net = Kt i - Tg - Td + m lc a_b - J w_b'` (with no base motion, `Kt i - Tg - Td`).
    #[inline(always)]
    pub(in crate::dynamics) fn net_torque_nm(&self, i_a: f64, tg_nm: f64, e: &PhysExo) -> f64 {
        self.kt_nm_per_a * i_a - tg_nm - e.td_nm + self.m_lc_kg_m * e.a_base_m_s2
            - self.j_kg_m2 * e.wdot_base_rad_s2
    }

    /// Friction torque on the relative rate `w = omega - w_b` (spec section 10.2):
    /// slip `|w| > w_z`: `Tf = [Tc + (Ts - Tc) exp(-(w/ws)^2)] sgn(w) + bv w`;
    /// stick `|w| <= w_z` (Karnopp): `Tf = clip(net, -Ts, Ts)`, so the relative acceleration
    /// is 0 while `|net| <= Ts`.
    #[inline(always)]
    pub(in crate::dynamics) fn friction_nm(&self, w_rel_rad_s: f64, net_nm: f64) -> f64 {
        let f = &self.friction;
        if w_rel_rad_s.abs() <= f.stick_band_rad_s {
            net_nm.clamp(-f.static_nm, f.static_nm)
        } else {
            let x = w_rel_rad_s * self.inv_stribeck_s_per_rad;
            let x2 = x * x;
            let stribeck = if x2 < STRIBECK_CUTOFF_X2 {
                (f.static_nm - f.coulomb_nm) * libm::exp(-x2)
            } else {
                0.0
            };
            (f.coulomb_nm + stribeck).copysign(w_rel_rad_s) + f.viscous_nm_s_per_rad * w_rel_rad_s
        }
    }

    /// The armature current and its derivative for the drive `D` (a `DRIVE_*` constant;
    /// the same as [`PhysicalModel::current`] with the drive resolved once per period).
    #[inline(always)]
    pub(in crate::dynamics) fn current_k<const D: u8>(
        &self,
        p: &PeriodInputs,
        i_state_a: f64,
        w_rel: f64,
    ) -> (f64, f64) {
        let lim = self.i_max_a;
        match D {
            DRIVE_INDUCTIVE => {
                let i = i_state_a.clamp(-lim, lim);
                (
                    i,
                    (p.v - self.r_ohm * i - self.ke_v_s_per_rad * w_rel) * p.drive_k,
                )
            }
            DRIVE_RESISTIVE => (
                ((p.v - self.ke_v_s_per_rad * w_rel) / self.r_ohm).clamp(-lim, lim),
                0.0,
            ),
            DRIVE_CURRENT => (i_state_a.clamp(-lim, lim), p.drive_k * (p.v - i_state_a)),
            // The stages carry i(t) of the closed form (within the limit: between i_ref and
            // the clamped i(t0)).
            _ => (i_state_a, 0.0),
        }
    }

    /// `x' = f(t, x)` for `x = (theta, omega, i)`:
    /// `theta' = omega`, `omega' = (Kt i - Tg - Td + m lc a_b - Tf) / J`, `i'` per the drive.
    /// `Tg = K sin(theta + phase)` is expanded around the sub-step start `theta0`, with
    /// `(s0, c0) = sin_cos(theta0 + phase)` and `th0p = theta0 + phase`; `FIRST` is the stage
    /// at the sub-step start (`theta = theta0`, so `sin(theta + phase) = s0`).
    /// `TG`: an imbalance (`K != 0`); `BASE`: base motion (without it `w_b = w_b' = a_b = 0`
    /// and their terms are skipped); `D`: the drive.
    #[inline(always)]
    pub(in crate::dynamics) fn deriv<
        const FIRST: bool,
        const TG: bool,
        const BASE: bool,
        const D: u8,
    >(
        &self,
        x: [f64; 3],
        e: &PhysExo,
        p: &PeriodInputs,
    ) -> [f64; 3] {
        let w_rel = if BASE { x[1] - e.w_base_rad_s } else { x[1] };
        let (i, di) = self.current_k::<D>(p, x[2], w_rel);
        let mut t_drive = self.kt_nm_per_a * i;
        if TG {
            // At `d = 0` the expansion is `s0 * 1 + c0 * 0 = s0` (a stuck axis; the first stage).
            let d = x[0] - p.th0;
            let sin = if FIRST || d == 0.0 {
                p.s0
            } else {
                sin_offset(p.th0p, p.s0, p.c0, d)
            };
            t_drive -= self.tg_gain_nm * sin;
        }
        t_drive -= e.td_nm;
        let mut net = t_drive;
        if BASE {
            t_drive += self.m_lc_kg_m * e.a_base_m_s2;
            net = t_drive - self.j_kg_m2 * e.wdot_base_rad_s2;
        }
        let tf = self.friction_nm(w_rel, net);
        [x[1], (t_drive - tf) * self.inv_j, di]
    }

    /// The inputs at one stage time (the oscillators at it), Td windows from `side`.
    #[inline(always)]
    pub(in crate::dynamics) fn stage_exo_at<const BASE: bool, const SINES: u8>(
        &self,
        p: &PeriodInputs,
        n: u64,
        side: Side,
        g: &Grid,
    ) -> PhysExo {
        let windows = match p.td_windows {
            Some(w) => w,
            None => self.td_windows_nm(g.time_s(n), side, g.tol_s),
        };
        // The sum of the sines starts at 0.0 (as in `td_sines_nm`); `windows` is never -0.
        let td_nm = match SINES {
            SINES_NONE => windows,
            SINES_ONE => windows + p.sine.amplitude_nm * p.sine.osc.sin,
            _ => windows + self.td_sines_nm(),
        };
        let mut e = PhysExo {
            td_nm,
            ..PhysExo::default()
        };
        if BASE {
            let b = &p.base;
            e.w_base_rad_s = b.rate_amplitude_rad_s * b.osc.sin;
            e.wdot_base_rad_s2 = p.base_wdot_amplitude * b.osc.cos;
            e.a_base_m_s2 = b.accel_amplitude_m_s2 * b.osc.sin;
        }
        e
    }

    /// Moves the oscillators of Td and of the base by `h/2`.
    #[inline(always)]
    pub(in crate::dynamics) fn advance_k<const BASE: bool, const SINES: u8>(
        &mut self,
        p: &mut PeriodInputs,
    ) {
        match SINES {
            SINES_NONE => {}
            SINES_ONE => p.sine.osc.advance(),
            _ => {
                for d in &mut self.td_sines {
                    d.osc.advance();
                }
            }
        }
        if BASE {
            p.base.osc.advance();
        }
    }

    /// The start of a period: `Phi(u_k)` and the drive input held over it, the oscillators
    /// seeded at `t_k`, the Td windows if they are constant over the period, and the variant
    /// of the sub-step for this axis's model.
    pub(in crate::dynamics) fn begin_period(
        &mut self,
        st: &State,
        n0: u64,
        u: f64,
        g: &Grid,
    ) -> PeriodInputs {
        let phi = self.sat.apply(u);
        let mut ref_at_limit = false;
        let (v, drive_k) = match self.drive {
            DriveModel::Current {
                gain_a_per_u,
                pole_per_s,
            } => {
                let i_ref = gain_a_per_u * phi;
                ref_at_limit = i_ref.abs() >= self.i_max_a;
                (i_ref.clamp(-self.i_max_a, self.i_max_a), pole_per_s)
            }
            DriveModel::VoltageInductive { inv_l_per_h } => (phi, inv_l_per_h),
            DriveModel::VoltageResistive => (phi, 0.0),
        };
        self.seed(g.time_s(n0));
        let td_windows =
            self.td_windows_constant_nm(g.time_s(n0), g.time_s(n0 + 2 * u64::from(g.substeps)), g);
        let (s0, c0) = libm::sincos(st.theta_rad + self.tg_phase_rad);
        let idle = Oscillator::new(0.0, 0.0);
        let base = self.base.unwrap_or(Base {
            rate_amplitude_rad_s: 0.0,
            accel_amplitude_m_s2: 0.0,
            osc: idle,
        });
        let sine = match self.td_sines.as_slice() {
            [s] => *s,
            _ => TdSine {
                amplitude_nm: 0.0,
                osc: idle,
            },
        };
        PeriodInputs {
            u,
            v,
            drive_k,
            ref_at_limit,
            td_windows,
            th0: st.theta_rad,
            th0p: st.theta_rad + self.tg_phase_rad,
            s0,
            c0,
            base,
            base_wdot_amplitude: base.rate_amplitude_rad_s * base.osc.omega_rad_s,
            sine,
            at_stop: false,
            stuck: self.stuck,
            x0: [0.0; 3],
            x: [0.0; 3],
            i_exact: [0.0; 2],
            k: [[0.0; 3]; 3],
            e: [PhysExo::default(); 3],
            stages: self.pick_stages(),
        }
    }

    /// The sub-step monomorphised for this model's imbalance, base motion, Td sines and drive.
    pub(in crate::dynamics) fn pick_stages(&self) -> [StageFn; 5] {
        fn d<const TG: bool, const BASE: bool, const SINES: u8>(m: &PhysicalModel) -> [StageFn; 5] {
            match m.drive {
                DriveModel::VoltageInductive { .. } => [
                    PhysicalModel::stage::<0, TG, BASE, SINES, DRIVE_INDUCTIVE>,
                    PhysicalModel::stage::<1, TG, BASE, SINES, DRIVE_INDUCTIVE>,
                    PhysicalModel::stage::<2, TG, BASE, SINES, DRIVE_INDUCTIVE>,
                    PhysicalModel::stage::<3, TG, BASE, SINES, DRIVE_INDUCTIVE>,
                    PhysicalModel::substep::<TG, BASE, SINES, DRIVE_INDUCTIVE>,
                ],
                DriveModel::VoltageResistive => [
                    PhysicalModel::stage::<0, TG, BASE, SINES, DRIVE_RESISTIVE>,
                    PhysicalModel::stage::<1, TG, BASE, SINES, DRIVE_RESISTIVE>,
                    PhysicalModel::stage::<2, TG, BASE, SINES, DRIVE_RESISTIVE>,
                    PhysicalModel::stage::<3, TG, BASE, SINES, DRIVE_RESISTIVE>,
                    PhysicalModel::substep::<TG, BASE, SINES, DRIVE_RESISTIVE>,
                ],
                DriveModel::Current { .. } if m.fast => [
                    PhysicalModel::stage::<0, TG, BASE, SINES, DRIVE_CURRENT_EXACT>,
                    PhysicalModel::stage::<1, TG, BASE, SINES, DRIVE_CURRENT_EXACT>,
                    PhysicalModel::stage::<2, TG, BASE, SINES, DRIVE_CURRENT_EXACT>,
                    PhysicalModel::stage::<3, TG, BASE, SINES, DRIVE_CURRENT_EXACT>,
                    PhysicalModel::substep::<TG, BASE, SINES, DRIVE_CURRENT_EXACT>,
                ],
                DriveModel::Current { .. } => [
                    PhysicalModel::stage::<0, TG, BASE, SINES, DRIVE_CURRENT>,
                    PhysicalModel::stage::<1, TG, BASE, SINES, DRIVE_CURRENT>,
                    PhysicalModel::stage::<2, TG, BASE, SINES, DRIVE_CURRENT>,
                    PhysicalModel::stage::<3, TG, BASE, SINES, DRIVE_CURRENT>,
                    PhysicalModel::substep::<TG, BASE, SINES, DRIVE_CURRENT>,
                ],
            }
        }
        fn s<const TG: bool, const BASE: bool>(m: &PhysicalModel) -> [StageFn; 5] {
            match m.td_sines.len() {
                0 => d::<TG, BASE, SINES_NONE>(m),
                1 => d::<TG, BASE, SINES_ONE>(m),
                _ => d::<TG, BASE, SINES_MANY>(m),
            }
        }
        match (self.tg_gain_nm != 0.0, self.base.is_some()) {
            (true, true) => s::<true, true>(self),
            (true, false) => s::<true, false>(self),
            (false, true) => s::<false, true>(self),
            (false, false) => s::<false, false>(self),
        }
    }

    /// Stage `S` (0..=3) of the RK4 sub-step from the half step `n`; stage 3 ends the
    /// sub-step: clamp `|i| <= i_max`; hard stop; stick: if `|w_rel| <= w_z` (or `w_rel`
    /// changed sign during the sub-step) and `|net| <= Ts`, snap `omega = w_b` (w_rel = 0
    /// exactly) and mark the axis stuck. The stage inputs and slopes are carried in `p`.
    /// The other const parameters are those of [`PhysicalModel::deriv`] and
    /// [`Self::advance_k`]. The stages are separate calls so that the stages of several axes
    /// can be interleaved (see [`run_lanes`]).
    #[inline(always)]
    pub(in crate::dynamics) fn stage<
        const S: u8,
        const TG: bool,
        const BASE: bool,
        const SINES: u8,
        const D: u8,
    >(
        &mut self,
        st: &mut State,
        p: &mut PeriodInputs,
        n: u64,
        g: &Grid,
        limit_rad: Option<f64>,
    ) {
        let (h, hh) = (g.h_s, g.half_h_s);
        match S {
            0 => {
                p.e[0] = self.stage_exo_at::<BASE, SINES>(p, n, Side::Right, g);
                self.advance_k::<BASE, SINES>(p);
                p.e[1] = self.stage_exo_at::<BASE, SINES>(p, n + 1, Side::Right, g);
                self.advance_k::<BASE, SINES>(p);
                p.e[2] = self.stage_exo_at::<BASE, SINES>(p, n + 2, Side::Left, g);
                let x0 = [st.theta_rad, st.omega_rad_s, st.current_a];
                p.x0 = x0;
                p.th0 = x0[0];
                p.th0p = x0[0] + self.tg_phase_rad;
                if D == DRIVE_CURRENT_EXACT {
                    // i(t0 + s) = i_ref + (i0 - i_ref) exp(-2 pi f_bw s), i_ref held.
                    let [dh, df] = self.current_decay;
                    p.i_exact = [p.v + (x0[2] - p.v) * dh, p.v + (x0[2] - p.v) * df];
                }
                let k1 = self.deriv::<true, TG, BASE, D>(x0, &p.e[0], p);
                p.k[0] = k1;
                p.x = [x0[0] + hh * k1[0], x0[1] + hh * k1[1], x0[2] + hh * k1[2]];
                if D == DRIVE_CURRENT_EXACT {
                    p.x[2] = p.i_exact[0];
                }
            }
            1 => {
                let x0 = p.x0;
                let k2 = self.deriv::<false, TG, BASE, D>(p.x, &p.e[1], p);
                p.k[1] = k2;
                p.x = [x0[0] + hh * k2[0], x0[1] + hh * k2[1], x0[2] + hh * k2[2]];
                if D == DRIVE_CURRENT_EXACT {
                    p.x[2] = p.i_exact[0];
                }
            }
            2 => {
                let x0 = p.x0;
                let k3 = self.deriv::<false, TG, BASE, D>(p.x, &p.e[1], p);
                p.k[2] = k3;
                p.x = [x0[0] + h * k3[0], x0[1] + h * k3[1], x0[2] + h * k3[2]];
                if D == DRIVE_CURRENT_EXACT {
                    p.x[2] = p.i_exact[1];
                }
            }
            _ => {
                let k4 = self.deriv::<false, TG, BASE, D>(p.x, &p.e[2], p);
                self.end_substep::<TG, BASE, D>(st, p, k4, h / 6.0, limit_rad);
            }
        }
    }

    /// A whole sub-step: the four stages of [`Self::stage`] in one call (one axis alone).
    pub(in crate::dynamics) fn substep<
        const TG: bool,
        const BASE: bool,
        const SINES: u8,
        const D: u8,
    >(
        &mut self,
        st: &mut State,
        p: &mut PeriodInputs,
        n: u64,
        g: &Grid,
        limit_rad: Option<f64>,
    ) {
        self.stage::<0, TG, BASE, SINES, D>(st, p, n, g, limit_rad);
        self.stage::<1, TG, BASE, SINES, D>(st, p, n, g, limit_rad);
        self.stage::<2, TG, BASE, SINES, D>(st, p, n, g, limit_rad);
        self.stage::<3, TG, BASE, SINES, D>(st, p, n, g, limit_rad);
    }

    /// The RK4 update from the slopes `p.k` and `k4`, then the current clamp, the hard stop
    /// and the stick check of [`Self::stage`].
    #[inline(always)]
    pub(in crate::dynamics) fn end_substep<const TG: bool, const BASE: bool, const D: u8>(
        &mut self,
        st: &mut State,
        p: &mut PeriodInputs,
        k4: [f64; 3],
        h6: f64,
        limit_rad: Option<f64>,
    ) {
        let lim = self.i_max_a;
        let (x0, [k1, k2, k3]) = (p.x0, p.k);
        let [e_start, _, e_end] = p.e;
        let th0 = x0[0];
        let w_rel_start = if BASE {
            x0[1] - e_start.w_base_rad_s
        } else {
            x0[1]
        };

        st.theta_rad = x0[0] + h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0]);
        st.omega_rad_s = x0[1] + h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1]);
        st.current_a = if D == DRIVE_CURRENT_EXACT {
            p.i_exact[1]
        } else {
            (x0[2] + h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])).clamp(-lim, lim)
        };
        p.at_stop = hard_stop(st, limit_rad);

        // Stick check at the end of the sub-step. sin_cos(theta + phase) is carried from the
        // sub-step start by the rotation of sin_cos_offset (exact sin_cos once a period).
        let mut tg = 0.0;
        if TG {
            // theta unchanged (a stuck axis): the rotation by 0 is the identity.
            let d = st.theta_rad - th0;
            if d != 0.0 {
                (p.s0, p.c0) = sin_cos_offset(p.th0p, p.s0, p.c0, d);
            }
            tg = self.tg_gain_nm * p.s0;
        }
        let w_rel = if BASE {
            st.omega_rad_s - e_end.w_base_rad_s
        } else {
            st.omega_rad_s
        };
        if D == DRIVE_RESISTIVE {
            st.current_a = self.current_k::<D>(p, 0.0, w_rel).0;
        }
        // net = Kt i - Tg - Td + m lc a_b - J w_b'.
        let mut net = self.kt_nm_per_a * st.current_a - tg - e_end.td_nm;
        if BASE {
            net = net + self.m_lc_kg_m * e_end.a_base_m_s2 - self.j_kg_m2 * e_end.wdot_base_rad_s2;
        }
        p.stuck = (w_rel.abs() <= self.friction.stick_band_rad_s || w_rel * w_rel_start < 0.0)
            && net.abs() <= self.friction.static_nm;
        if p.stuck {
            st.omega_rad_s = if BASE { e_end.w_base_rad_s } else { 0.0 };
            if D == DRIVE_RESISTIVE {
                st.current_a = self.current_k::<D>(p, 0.0, 0.0).0;
            }
        }
    }

    /// The status bits at the end of a period (and the stick state kept for the next one).
    pub(in crate::dynamics) fn end_period(&mut self, st: &State, p: &PeriodInputs) -> u32 {
        self.stuck = p.stuck;
        let mut bits = 0;
        if p.at_stop {
            bits |= status::AT_STOP;
        }
        if self.stuck {
            bits |= status::STUCK;
        }
        if p.u.abs() >= self.sat.phi_max || p.ref_at_limit || st.current_a.abs() >= self.i_max_a {
            bits |= status::SATURATED;
        }
        bits
    }

    /// The stick state at `t = 0` with the axis at rest relative to the base and `i = 0`.
    pub(in crate::dynamics) fn initially_stuck(&self, st: &State) -> bool {
        let e = self.exo(0.0, Side::Right, 0.0);
        let w_rel = st.omega_rad_s - e.w_base_rad_s;
        let tg = self.tg_gain_nm * libm::sin(st.theta_rad + self.tg_phase_rad);
        w_rel.abs() <= self.friction.stick_band_rad_s
            && self.net_torque_nm(st.current_a, tg, &e).abs() <= self.friction.static_nm
    }
}
