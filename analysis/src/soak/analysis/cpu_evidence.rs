//! What a soak measured of who held the CPU (`rt::sched`), over every period: the evidence
//! the harness stalls' attribution rests on, summed for the report.

use serde::{Deserialize, Serialize};

use crate::soak::record::PeriodRecord;

/// What the run measured of who held the CPU (`rt::sched`), over every period: how many
/// periods carried each measure, and what they sum to. `null` sums: never measured.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct CpuEvidence {
    /// Periods whose record carried the controller step's thread CPU time, the controller
    /// thread's run-queue wait, the plant thread's run-queue wait.
    pub controller_cpu_periods: u64,
    pub controller_sched_periods: u64,
    pub plant_sched_periods: u64,
    /// Largest thread CPU time of one controller step, us.
    pub controller_step_cpu_max_us: Option<f64>,
    /// Run-queue wait (runnable, not running) over the run of the controller's thread and
    /// of the plant's, ms.
    pub controller_sched_wait_ms: Option<f64>,
    pub plant_sched_wait_ms: Option<f64>,
}

impl CpuEvidence {
    /// Adds period `r` (`prev_ctrl`, `prev_plant`: the previous cumulative waits, ns).
    pub(super) fn add(
        &mut self,
        r: &PeriodRecord,
        prev_ctrl: Option<u64>,
        prev_plant: Option<u64>,
    ) {
        let add = |sum: &mut Option<f64>, now: Option<u64>, prev: Option<u64>| {
            if let Some(n) = now {
                let d = prev.map_or(0, |p| n.saturating_sub(p));
                *sum = Some(sum.unwrap_or(0.0) + d as f64 * 1e-6);
            }
        };
        if let Some(c) = r.ctrl_cpu_ns {
            self.controller_cpu_periods += 1;
            let us = c as f64 * 1e-3;
            self.controller_step_cpu_max_us =
                Some(self.controller_step_cpu_max_us.map_or(us, |m| m.max(us)));
        }
        self.controller_sched_periods += u64::from(r.ctrl_sched_wait_total_ns.is_some());
        self.plant_sched_periods += u64::from(r.plant_sched_wait_total_ns.is_some());
        add(
            &mut self.controller_sched_wait_ms,
            r.ctrl_sched_wait_total_ns,
            prev_ctrl,
        );
        add(
            &mut self.plant_sched_wait_ms,
            r.plant_sched_wait_total_ns,
            prev_plant,
        );
    }
}
