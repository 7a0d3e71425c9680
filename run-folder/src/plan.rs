//! What a run's configuration resolves to: its iceoryx2 services, its scenario (the folder's
//! own copy) and its plan.

use anyhow::Context;
use scenarios::plan::{plan, RunFilter, RunPlan};
use transport::ipc::IpcConfig;

use crate::RunConfig;

impl RunConfig {
    /// The iceoryx2 configuration of the run.
    pub fn ipc(&self) -> IpcConfig {
        // A key that does not parse is no key: the other processes' MACs then fail, and the
        // run stops on it, loudly.
        let key = self
            .link_key
            .as_deref()
            .and_then(|h| transport::wire::LinkKey::from_hex(h).ok());
        IpcConfig::new(self.run_id.clone(), self.lockstep).with_key(key)
    }

    /// The key whose MAC the run's CAN FD frames carry (docs/protocol.md, "The MAC on CAN
    /// FD"): a keyed run over CAN FD between the harness's own plant emulator and controller
    /// process. `None` over classic CAN (no room), and with a drive on the bus (`--no-plant`,
    /// `hil drive-emulator`: a drive knows no key). A key that does not parse is no key, as
    /// for [`RunConfig::ipc`].
    pub fn can_fd_key(&self) -> Option<transport::wire::LinkKey> {
        let fd = matches!(self.link, crate::LinkSpec::Can { fd: true, .. });
        self.link_key
            .as_deref()
            .filter(|_| fd && !self.no_plant && !self.plant_is_drive)
            .and_then(|h| transport::wire::LinkKey::from_hex(h).ok())
    }

    /// The scenario the run ran: the folder's own resolved copy (`scenario.json`, written by
    /// `hil run`/`hil soak` before the processes start), or, in a folder older than that copy,
    /// the scenario file named in `run.json` as it is now (`from_folder` false).
    pub fn scenario(&self) -> anyhow::Result<(scenarios::Scenario, bool)> {
        let own = self.folder().scenario();
        if own.exists() {
            return Ok((scenarios::load(&own)?.scenario, true));
        }
        Ok((scenarios::load(&self.scenario)?.scenario, false))
    }

    /// Loads the scenario (see [`Self::scenario`]) and resolves this run's plan (with the
    /// duration override applied).
    pub fn plan(&self) -> anyhow::Result<(scenarios::Scenario, RunPlan)> {
        let (mut s, _) = self.scenario()?;
        if let Some(d) = self.duration_s {
            s.duration_s = d;
        }
        let controllers = self
            .controllers
            .iter()
            .map(|c| {
                ::controller::LawKind::from_name(c).with_context(|| format!("unknown law {c}"))
            })
            .collect::<anyhow::Result<Vec<_>>>()?;
        let plans = plan(
            &s,
            &RunFilter {
                controllers,
                seeds: Some(vec![self.seed]),
            },
        )?;
        let p = plans
            .into_iter()
            .nth(self.plan_index)
            .with_context(|| format!("the scenario has no plan {}", self.plan_index))?;
        Ok((s, p))
    }
}
