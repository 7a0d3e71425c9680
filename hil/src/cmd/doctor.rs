//! `hil doctor [--json OUT]`: what this machine grants a real-time run, and what to change.
//!
//! Each check says what it found, whether a real-time run gets what it asks for (`ok`), runs
//! with less (`warn`: the run goes on, its report says what was refused) or cannot run
//! (`fail`), and the exact change where one helps (the `/etc/security/limits.d` lines or the
//! `setcap` command). A check that cannot be measured here says so (`not_measured`), never
//! ok. Exit 0 when nothing is `fail` or `warn`, 1 otherwise, 2 on an error.

use std::path::PathBuf;

use anyhow::Result;
use clap::Parser;
use serde::Serialize;

#[derive(Debug, Parser)]
pub struct Args {
    /// Also write the checks as JSON to this file.
    #[arg(long, value_name = "OUT")]
    pub json: Option<PathBuf>,
}

/// How a check came out.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Status {
    Ok,
    Warn,
    Fail,
    NotMeasured,
}

/// One check: what was found and, where it helps, what to change.
#[derive(Debug, Clone, Serialize)]
pub struct Check {
    pub name: &'static str,
    pub status: Status,
    pub found: String,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fix: Option<String>,
}

/// The SCHED_FIFO priority `hil run` asks for by default (`--priority`).
const DEFAULT_PRIORITY: u64 = 80;

fn check(name: &'static str, status: Status, found: String, fix: Option<String>) -> Check {
    Check {
        name,
        status,
        found,
        fix,
    }
}

fn user_name() -> String {
    std::env::var("USER")
        .or_else(|_| std::env::var("LOGNAME"))
        .unwrap_or_else(|_| format!("#{}", nix::unistd::geteuid()))
}

/// The effective capabilities of this process (`CapEff` of `/proc/self/status`).
fn effective_caps() -> Option<u64> {
    let s = std::fs::read_to_string("/proc/self/status").ok()?;
    let hex = s.lines().find_map(|l| l.strip_prefix("CapEff:"))?.trim();
    u64::from_str_radix(hex, 16).ok()
}

const CAP_IPC_LOCK: u32 = 14;
const CAP_SYS_NICE: u32 = 23;

fn has_cap(caps: Option<u64>, cap: u32) -> bool {
    caps.is_some_and(|c| c & (1 << cap) != 0)
}

fn limit_text(v: nix::libc::rlim_t) -> String {
    if v == nix::libc::RLIM_INFINITY {
        "unlimited".into()
    } else {
        v.to_string()
    }
}

fn setcap_fix() -> String {
    let exe = std::env::current_exe()
        .map(|p| p.display().to_string())
        .unwrap_or_else(|_| "$(command -v hil)".into());
    format!("sudo setcap cap_sys_nice,cap_ipc_lock+ep {exe}")
}

fn user_check() -> Check {
    let euid = nix::unistd::geteuid().as_raw();
    if euid == 0 {
        check(
            "user",
            Status::Warn,
            "running as root: not needed, and on the bench a mistake moves a real motor".into(),
            Some(
                "run as a normal user with the real-time limits below (or the capabilities on \
                 the binary); `hil run --no-plant` refuses root unless given --allow-root"
                    .into(),
            ),
        )
    } else {
        check(
            "user",
            Status::Ok,
            format!("uid {euid} ({})", user_name()),
            None,
        )
    }
}

fn rtprio_check(caps: Option<u64>) -> Check {
    use nix::sys::resource::{getrlimit, Resource};
    if has_cap(caps, CAP_SYS_NICE) {
        return check(
            "rtprio",
            Status::Ok,
            "CAP_SYS_NICE: any SCHED_FIFO priority".into(),
            None,
        );
    }
    match getrlimit(Resource::RLIMIT_RTPRIO) {
        Ok((soft, hard)) => {
            let ok = soft == nix::libc::RLIM_INFINITY || soft >= DEFAULT_PRIORITY;
            check(
                "rtprio",
                if ok { Status::Ok } else { Status::Warn },
                format!(
                    "RLIMIT_RTPRIO soft {} hard {} (hil run asks for {DEFAULT_PRIORITY})",
                    limit_text(soft),
                    limit_text(hard)
                ),
                (!ok).then(|| {
                    format!(
                        "add to /etc/security/limits.d/gimbal-hil.conf: `{} - rtprio 90` \
                         (then log in again), or: {}",
                        user_name(),
                        setcap_fix()
                    )
                }),
            )
        }
        Err(e) => check(
            "rtprio",
            Status::NotMeasured,
            format!("getrlimit: {e}"),
            None,
        ),
    }
}

fn memlock_check(caps: Option<u64>) -> Check {
    use nix::sys::resource::{getrlimit, Resource};
    if has_cap(caps, CAP_IPC_LOCK) {
        return check(
            "memlock",
            Status::Ok,
            "CAP_IPC_LOCK: mlockall of any size".into(),
            None,
        );
    }
    match getrlimit(Resource::RLIMIT_MEMLOCK) {
        Ok((soft, hard)) => {
            let ok = soft == nix::libc::RLIM_INFINITY;
            check(
                "memlock",
                if ok { Status::Ok } else { Status::Warn },
                format!(
                    "RLIMIT_MEMLOCK soft {} hard {} bytes (mlockall of the loop's processes)",
                    limit_text(soft),
                    limit_text(hard)
                ),
                (!ok).then(|| {
                    format!(
                        "add to /etc/security/limits.d/gimbal-hil.conf: `{} - memlock \
                         unlimited` (then log in again), or: {}",
                        user_name(),
                        setcap_fix()
                    )
                }),
            )
        }
        Err(e) => check(
            "memlock",
            Status::NotMeasured,
            format!("getrlimit: {e}"),
            None,
        ),
    }
}

fn read_trim(path: &str) -> Option<String> {
    std::fs::read_to_string(path)
        .ok()
        .map(|s| s.trim().to_string())
}

fn throttling_check() -> Check {
    let runtime = read_trim("/proc/sys/kernel/sched_rt_runtime_us");
    let period = read_trim("/proc/sys/kernel/sched_rt_period_us");
    match (runtime, period) {
        (Some(r), Some(p)) => {
            let found = format!("sched_rt_runtime_us {r} of sched_rt_period_us {p}");
            // The loop never spins a period away: the default throttling (95 %) is what it
            // is built for. -1 (no throttling) lets a runaway FIFO thread hang a CPU.
            if r == "-1" {
                check(
                    "rt_throttling",
                    Status::Warn,
                    format!("{found}: off; a runaway SCHED_FIFO thread can hang its CPU"),
                    Some("echo 950000 | sudo tee /proc/sys/kernel/sched_rt_runtime_us".into()),
                )
            } else {
                check("rt_throttling", Status::Ok, found, None)
            }
        }
        _ => check(
            "rt_throttling",
            Status::NotMeasured,
            "/proc/sys/kernel/sched_rt_* unreadable".into(),
            None,
        ),
    }
}

fn dma_latency_check() -> Check {
    let path = "/dev/cpu_dma_latency";
    match std::fs::OpenOptions::new().write(true).open(path) {
        Ok(_) => check(
            "cpu_dma_latency",
            Status::Ok,
            format!("{path} writable: deep C-states held off during a run"),
            None,
        ),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => check(
            "cpu_dma_latency",
            Status::Ok,
            format!("{path} absent (no PM QoS here: nothing to hold off)"),
            None,
        ),
        Err(e) => check(
            "cpu_dma_latency",
            Status::Warn,
            format!("{path}: {e}: C-state exits may add wake-up latency"),
            Some(format!(
                "a udev rule giving the user's group write access to {path}, e.g. \
                 `KERNEL==\"cpu_dma_latency\", GROUP=\"realtime\", MODE=\"0660\"`"
            )),
        ),
    }
}

fn isolation_check() -> Check {
    let isolated = read_trim("/sys/devices/system/cpu/isolated").unwrap_or_default();
    let nohz = read_trim("/sys/devices/system/cpu/nohz_full").unwrap_or_default();
    let cpus = std::thread::available_parallelism().map_or(0, |n| n.get());
    if isolated.is_empty() {
        check(
            "cpu_isolation",
            Status::Warn,
            format!(
                "no isolated CPU ({cpus} online): the loop shares its CPUs with everything else"
            ),
            Some(
                "boot with `isolcpus=1 nohz_full=1 rcu_nocbs=1` (a CPU for the plant and the \
                 controller) and pin the loop there"
                    .into(),
            ),
        )
    } else {
        check(
            "cpu_isolation",
            Status::Ok,
            format!("isolated CPUs {isolated}, nohz_full {nohz:?} ({cpus} online)"),
            None,
        )
    }
}

/// Whether a thread's CPU clock leaves out what the hypervisor stole: the kernel accounts steal
/// apart (`CONFIG_PARAVIRT_TIME_ACCOUNTING`, in the config when readable) and the hypervisor
/// reports some (the `steal` column of `/proc/stat`). The controller build's contract judges
/// its steps in CPU time; with steal in it a sound build could be blamed for the machine.
fn steal_accounting_check() -> Check {
    let config = std::process::Command::new("zcat")
        .arg("/proc/config.gz")
        .output()
        .ok()
        .filter(|o| o.status.success())
        .map(|o| String::from_utf8_lossy(&o.stdout).into_owned())
        .or_else(|| {
            let release = read_trim("/proc/sys/kernel/osrelease")?;
            std::fs::read_to_string(format!("/boot/config-{release}")).ok()
        });
    let no_steal_acc = read_trim("/proc/cmdline").is_some_and(|c| c.contains("no-steal-acc"));
    let steal_ticks = std::fs::read_to_string("/proc/stat").ok().and_then(|s| {
        let cpu = s.lines().next()?.split_whitespace().collect::<Vec<_>>();
        cpu.get(8)?.parse::<u64>().ok()
    });
    let paravirt = config.map(|c| c.contains("CONFIG_PARAVIRT_TIME_ACCOUNTING=y") && !no_steal_acc);
    let found = format!(
        "paravirt steal accounting: {}; steal so far: {}",
        match paravirt {
            Some(true) => "on",
            Some(false) => "off",
            None => "unknown (no kernel config readable)",
        },
        steal_ticks.map_or("unreadable".into(), |t| format!("{t} ticks"))
    );
    match (paravirt, steal_ticks) {
        (Some(false), Some(t)) if t > 0 => check(
            "steal_accounting",
            Status::Warn,
            format!("{found}: a step's CPU time includes what the hypervisor stole"),
            Some(
                "a kernel with CONFIG_PARAVIRT_TIME_ACCOUNTING=y (and no `no-steal-acc` on its \
                 command line)"
                    .into(),
            ),
        ),
        (Some(_), Some(_)) => check("steal_accounting", Status::Ok, found, None),
        _ => check("steal_accounting", Status::NotMeasured, found, None),
    }
}

fn ipc_dir_check() -> Check {
    let dir = transport::ipc::private::root_dir();
    match transport::ipc::private::private_root(&dir) {
        Ok(()) => check(
            "iceoryx2_dir",
            Status::Ok,
            format!(
                "{}: this user's, mode 0700; files prefixed {}",
                dir.display(),
                transport::ipc::private::prefix()
            ),
            None,
        ),
        Err(e) => check(
            "iceoryx2_dir",
            Status::Fail,
            e.to_string(),
            Some(format!(
                "remove it, or set {} to a directory of this user's",
                transport::ipc::private::IPC_DIR_ENV
            )),
        ),
    }
}

/// The CAN interfaces (`/sys/class/net/*/type` 280) with their bit rates from `ip -details`.
fn can_check() -> Check {
    let mut found = Vec::new();
    for e in std::fs::read_dir("/sys/class/net")
        .into_iter()
        .flatten()
        .flatten()
    {
        let name = e.file_name().to_string_lossy().to_string();
        if read_trim(&format!("/sys/class/net/{name}/type")).as_deref() != Some("280") {
            continue;
        }
        let state = read_trim(&format!("/sys/class/net/{name}/operstate")).unwrap_or_default();
        found.push(format!("{name} ({state}{})", can_bitrates(&name)));
    }
    if found.is_empty() {
        check(
            "can",
            Status::NotMeasured,
            "no CAN interface (the kernel may have no CAN: scripts/vcan-in-vm runs the CAN tests)"
                .into(),
            Some("sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && sudo ip link set vcan0 up".into()),
        )
    } else {
        check("can", Status::Ok, found.join(", "), None)
    }
}

fn can_bitrates(iface: &str) -> String {
    let Ok(o) = std::process::Command::new("ip")
        .args(["-details", "-json", "link", "show", "dev", iface])
        .output()
    else {
        return ", bit rate not measured: no `ip`".into();
    };
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap_or_default();
    let info = &v[0]["linkinfo"]["info_data"];
    let rate = info["bittiming"]["bitrate"].as_u64();
    let data = info["data_bittiming"]["bitrate"].as_u64();
    match (rate, data) {
        (Some(r), Some(d)) => format!(", {r} bit/s, FD data {d} bit/s"),
        (Some(r), None) => format!(", {r} bit/s"),
        _ => ", no bit rate (virtual)".into(),
    }
}

/// Every check, in order.
pub fn checks() -> Vec<Check> {
    let caps = effective_caps();
    vec![
        user_check(),
        rtprio_check(caps),
        memlock_check(caps),
        throttling_check(),
        dma_latency_check(),
        isolation_check(),
        steal_accounting_check(),
        ipc_dir_check(),
        can_check(),
    ]
}

pub fn run(a: Args) -> Result<bool> {
    let checks = checks();
    for c in &checks {
        let tag = match c.status {
            Status::Ok => "ok  ",
            Status::Warn => "WARN",
            Status::Fail => "FAIL",
            Status::NotMeasured => "n/m ",
        };
        println!("{tag} {:<16} {}", c.name, c.found);
        if let Some(f) = &c.fix {
            println!("     {:<16} fix: {f}", "");
        }
    }
    if let Some(out) = &a.json {
        let v = serde_json::json!({ "checks": checks });
        super::write_file(out, &serde_json::to_vec_pretty(&v)?)?;
    }
    Ok(checks
        .iter()
        .all(|c| matches!(c.status, Status::Ok | Status::NotMeasured)))
}

/// Root is not needed for a run; with a real drive (`--no-plant`) it is refused unless
/// `allow_root`, otherwise said once on stderr.
pub fn check_user(no_plant: bool, allow_root: bool) -> Result<()> {
    if nix::unistd::geteuid().as_raw() != 0 || allow_root {
        return Ok(());
    }
    if no_plant {
        anyhow::bail!(
            "--no-plant drives a real motor and this is root: run as a normal user with the \
             real-time limits `hil doctor` names, or give --allow-root"
        );
    }
    eprintln!(
        "warning: running as root, which a run does not need (`hil doctor` says what a normal \
         user needs)"
    );
    Ok(())
}
