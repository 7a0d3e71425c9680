#!/usr/bin/env python3
"""Regenerates the tables and the checked figures of docs/paper-reproduction.md and the
sim_speed_x table of docs/performance.md.

Usage (from the workspace root, Python 3.11, standard library only):

    cargo build --release --bin hil
    python3 scripts/seed-spread.py [--hil target/release/hil] [--seeds 10] [--out /tmp/seed-spread]

It runs, through `hil sim ... --json OUT -q`:

* scenarios/paper-sine.json and scenarios/paper-steps.json with `--seed 0 ... --seed N-1`
  (Case 1 and Case 2 tables: the seed-0 value and the min-max over the seeds, and the spread
  (max - min) / |mean| in % per metric);
* scenarios/bench-sine.json, bench-steps.json, three-axis-scan.json with seed 0;
* a copy of paper-sine.json in the --out directory with `"metrics": {"convergence_band_deg": 0.01}`;
* paper-sine seed 0 with `--trace`, to list when the Proposed method's kbar is at lambda*ka
  after the 0.6 s onset of delta_add, and the largest adaptive estimates;
* paper-steps seed 0 with `--trace`, for the 10-90 % rise and the 90 -> 98 % segment;
* PID-only copies of paper-steps.json with delta = 0, a hard clip, or phi_max = 1e9, for the
  PID overshoot against the linear 25.7 %;
* Proposed-only copies of bench-sine/bench-steps without Coulomb and static friction, and of
  paper-steps with the bench gain set and delta = 0;

and prints Markdown to stdout, plus two stdlib-only linear PID checks (continuous vs 1 ms ZOH
overshoot for Kd = 5 and Kd = 0.5). The JSON reports and traces stay in --out.
The scenario files in scenarios/ are only read, never changed.
"""
import argparse, copy, csv, json, math, os, statistics, subprocess, sys

ROOT = os.path.join(os.path.dirname(os.path.abspath(__file__)), "..")
DEG = 180 / math.pi


def hil(exe, scenario, out, seeds, trace=None):
    cmd = [exe, "sim", scenario, "--json", out, "-q"]
    for s in seeds:
        cmd += ["--seed", str(s)]
    if trace:
        cmd += ["--trace", trace]
    subprocess.run(cmd, check=True, cwd=ROOT, stdout=sys.stderr)
    with open(out) as f:
        return json.load(f)


def fmt(x, sig=4):
    if x is None:
        return "never"
    if x == 0:
        return "0"
    if abs(x) >= 1e-3 and abs(x) < 1e4:
        d = max(0, sig - 1 - int(math.floor(math.log10(abs(x)))))
        return f"{x:.{d}f}"
    return f"{x:.{sig - 1}e}"


def cell(vals, seed0):
    """seed-0 value and [min-max] over the seeds (a None anywhere is reported)."""
    if all(v is None for v in vals):
        return "never"
    if any(v is None for v in vals):
        n = sum(v is None for v in vals)
        good = [v for v in vals if v is not None]
        return f"{fmt(seed0)} [{fmt(min(good))} .. {fmt(max(good))}; {n}x none]"
    lo, hi = min(vals), max(vals)
    if lo == hi:
        return f"{fmt(seed0)} (all seeds)"
    return f"{fmt(seed0)} [{fmt(lo)} .. {fmt(hi)}]"


def spread(vals):
    vals = [v for v in vals if v is not None]
    if len(vals) < 2:
        return "-"
    m = statistics.fmean(vals)
    if m == 0:
        return "-"
    return f"{100 * (max(vals) - min(vals)) / abs(m):.1f}"


def by_label(report):
    out = {}
    for r in report["runs"]:
        out.setdefault(r["label"], {})[r["seed"]] = r
    return out


def get(run, path):
    x = run["axes"]["A"]
    for p in path.split("/"):
        x = x[int(p)] if p.isdigit() else x[p]
    return x


SINE = [("pos_mae_deg", "pos MAE (deg)"), ("pos_rms_deg", "pos RMS (deg)"),
        ("spd_mae_dps", "spd MAE (deg/s)"), ("spd_rms_dps", "spd RMS (deg/s)"),
        ("convergence_s", "conv. (s)"), ("phase_lag_rad", "phase lag (rad)"),
        ("pre_disturbance/pos_mae_deg", "pre-0.6 s pos MAE (deg)"),
        ("pre_disturbance/pos_rms_deg", "pre-0.6 s pos RMS (deg)")]
STEP = [("rise_s", "rise (s)"), ("settling_s", "settling (s)"), ("overshoot_pct", "overshoot (%)"),
        ("ss_rms_deg", "ss RMS (deg)"), ("ss_rms_from_settle_deg", "ss RMS from settle (deg)")]


def table(head, rows):
    print("| " + " | ".join(head) + " |")
    print("|" + "---|" * len(head))
    for r in rows:
        print("| " + " | ".join(r) + " |")
    print()


def sine_tables(rep, seeds, title):
    runs = by_label(rep)
    halves = [SINE[:4], SINE[4:]]
    for i, cols in enumerate(halves):
        print(f"{title} ({'window W = [0.2, 2.0] s' if i == 0 else 'convergence search up to 0.6 s; phase lag over W; pre-disturbance window [0.2, 0.6) s'}): seed 0 [min-max over seeds {seeds[0]}-{seeds[-1]}]\n")
        rows = []
        for lab, by_seed in runs.items():
            rows.append([lab] + [cell([get(by_seed[s], k) for s in seeds], get(by_seed[0], k)) for k, _ in cols])
        table(["run"] + [h for _, h in cols], rows)
    print(f"{title}: seed spread (max - min) / |mean| over seeds {seeds[0]}-{seeds[-1]}, %\n")
    rows = []
    for lab, by_seed in runs.items():
        rows.append([lab] + [spread([get(by_seed[s], k) for s in seeds]) for k, _ in SINE])
    table(["run"] + [h.split(" (")[0] for _, h in SINE], rows)


def step_tables(rep, seeds, title, spread_table=True):
    runs = by_label(rep)
    print(f"{title}: seed 0 [min-max over seeds {seeds[0]}-{seeds[-1]}]\n" if len(seeds) > 1 else f"{title}: seed 0\n")
    rows, srows = [], []
    for lab, by_seed in runs.items():
        for j, st in enumerate(by_seed[seeds[0]]["axes"]["A"]["steps"]):
            name = [lab, f"{st['amplitude_deg']:g}"]
            if len(seeds) > 1:
                rows.append(name + [cell([get(by_seed[s], f"steps/{j}/{k}") for s in seeds], st[k]) for k, _ in STEP])
                srows.append(name + [spread([get(by_seed[s], f"steps/{j}/{k}") for s in seeds]) for k, _ in STEP])
            else:
                rows.append(name + [fmt(st[k]) for k, _ in STEP])
    table(["run", "step (deg)"] + [h for _, h in STEP], rows)
    if spread_table and srows:
        print(f"{title}: seed spread (max - min) / |mean|, %\n")
        table(["run", "step (deg)"] + [h.split(" (")[0] for _, h in STEP], srows)


def sine_seed0(rep, title):
    print(f"{title}: seed 0\n")
    rows = [[r["label"]] + [fmt(get(r, k)) for k, _ in SINE] for r in rep["runs"]]
    table(["run"] + [h for _, h in SINE], rows)


def trace_rows(path, run):
    with open(path) as f:
        return [r for r in csv.DictReader(f) if r["run"] == str(run)]


def proposed_trace(path, rep):
    print("Paper-sine seed 0 trace, the Proposed runs after t = 0.6 s "
          "(kbar = lambda*ka = 2000 when |e1| >= sigma1 = 0.01 rad or |e2| >= sigma2 = 0.01 rad/s):\n")
    rows = []
    for r in rep["runs"]:
        if r["controller"] != "proposed":
            continue
        R = [x for x in trace_rows(path, r["run_index"]) if float(x["t_s"]) >= 0.6 - 1e-9]
        f = lambda x, k: float(x[k])
        hi = [f(x, "t_s") for x in R if f(x, "A_kbar") >= 1999]
        e1 = [abs(f(x, "A_angle_rad") - f(x, "A_ref_rad")) for x in R]
        e2 = [abs(f(x, "A_rate_rad_s") - f(x, "A_ref_rad_s")) for x in R]
        spos = sum(f(x, "A_s") > 0 for x in R)
        rows.append([r["label"], str(len(hi)), f"{min(hi):.3f}-{max(hi):.3f}" if hi else "-",
                     fmt(max(e1) * DEG), fmt(max(e2) * DEG), f"{spos}/{len(R)}",
                     fmt(max(f(x, "A_d0h") for x in R)), fmt(max(f(x, "A_d2h") for x in R)),
                     fmt(statistics.median(f(x, "A_kbar") for x in R))])
    table(["run", "samples at kbar = 2000", "when (s)", "max abs e1 (deg)", "max abs e2 (deg/s)",
           "samples with s > 0", "max d0h", "max d2h", "median kbar"], rows)


def step_kinematics(path, rep):
    print("Paper-steps seed 0 trace: 10-90 % rise and 90 -> 98 % segment, s "
          "(ideal surface, spec section 9: 0.1106/0.1306/0.1408 and 0.0430/0.0611/0.0757)\n")
    rows = []
    for r in rep["runs"]:
        R = trace_rows(path, r["run_index"])
        row = [r["label"]]
        for t0, a in [(0, 2), (1, 5), (2, 10)]:
            W = [(float(x["t_s"]) - t0, float(x["A_angle_rad"]) * DEG) for x in R
                 if t0 - 1e-9 <= float(x["t_s"]) <= t0 + 0.5 + 1e-9]
            first = lambda p: next((t for t, th in W if th >= p * a), None)
            t10, t90, t98 = first(0.1), first(0.9), first(0.98)
            row.append(f"{t90 - t10:.3f} / {t98 - t90:.3f}" if None not in (t10, t90, t98) else "-")
        rows.append(row)
    table(["run", "2 deg", "5 deg", "10 deg"], rows)


def pid_linear(kd, zoh, h=1e-5, T=1.0):
    """Linear PID loop on theta'' = -0.5 theta' + 25 u, unit step, no saturation or disturbance."""
    th = w = I = u = 0.0
    Ts, per, traj = 1e-3, 100, []
    for i in range(int(round(T / h))):
        if not zoh or i % per == 0:
            e = th - 1
            u = -(1000 * e + 5 * I + kd * w)
            I += (Ts if zoh else h) * e
        f = lambda a, b: (b, -0.5 * b + 25 * u)
        k1 = f(th, w); k2 = f(th + h / 2 * k1[0], w + h / 2 * k1[1])
        k3 = f(th + h / 2 * k2[0], w + h / 2 * k2[1]); k4 = f(th + h * k3[0], w + h * k3[1])
        th += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        w += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        traj.append(th)
    n = len(traj)
    return 100 * (max(traj) - 1), statistics.stdev(traj[int(0.4 * n):int(0.5 * n)]), statistics.stdev(traj[int(0.9 * n):])


def pid_saturation(exe, o):
    """PID step overshoot on copies of paper-steps.json with the saturation / disturbance changed."""
    with open(os.path.join(ROOT, "scenarios", "paper-steps.json")) as f:
        base = json.load(f)
    variants = [("shipped (tanh, paper delta)", {}),
                ("tanh, delta = 0", {"disturbance": "none"}),
                ("hard clip, paper delta", {"saturation": "clip"}),
                ("phi_max = 1e9 (linear), delta = 0", {"phi_max": 1e9, "disturbance": "none"})]
    rows = []
    for i, (name, mod) in enumerate(variants):
        sc = copy.deepcopy(base)
        sc["name"], sc["gates"] = f"paper-steps-pid-{i}", []
        sc["runs"] = [r for r in sc["runs"] if r["controller"] == "pid"]
        sc["axes"]["A"]["plant"]["dynamics"]["reference"].update(mod)
        path = o(f"paper-steps-pid-{i}.json")
        with open(path, "w") as f:
            json.dump(sc, f, indent=1)
        rep = hil(exe, path, o(f"paper-steps-pid-{i}-report.json"), [0])
        rows.append([name] + [fmt(st["overshoot_pct"]) for st in rep["runs"][0]["axes"]["A"]["steps"]])
    print("## PID step overshoot (%), seed 0, copies of paper-steps.json\n")
    table(["plant variant", "2 deg", "5 deg", "10 deg"], rows)


def strip_friction(o):
    if isinstance(o, dict):
        for k, v in o.items():
            if k == "friction":
                v.update(coulomb_nm=0.0, static_nm=0.0)
            else:
                strip_friction(v)
    elif isinstance(o, list):
        for v in o:
            strip_friction(v)


def proposed_bench_gains(exe, o):
    """The Proposed law with the bench gain set: bench scenarios without Coulomb/static friction,
    and the ideal reference plant (delta = 0, no sensors) with "gains": {"preset": "bench"}."""
    def load(n):
        with open(os.path.join(ROOT, "scenarios", n)) as f:
            return json.load(f)
    cases = []
    for n in ("bench-sine.json", "bench-steps.json"):
        sc = load(n)
        strip_friction(sc)
        cases.append((f"{n}, Coulomb = static = 0", sc))
    sc = load("paper-steps.json")
    sc["axes"]["A"]["gains"] = {"preset": "bench"}
    sc["axes"]["A"]["plant"]["dynamics"]["reference"]["disturbance"] = "none"
    cases.append(("paper-steps.json, bench gains, delta = 0", sc))
    rows = []
    for i, (name, sc) in enumerate(cases):
        sc["name"], sc["gates"] = f"proposed-bench-gains-{i}", []
        sc["runs"] = [r for r in sc["runs"] if r["controller"] == "proposed"]
        path = o(f"proposed-bench-gains-{i}.json")
        with open(path, "w") as f:
            json.dump(sc, f, indent=1)
        rep = hil(exe, path, o(f"proposed-bench-gains-{i}-report.json"), [0])
        for r in rep["runs"]:
            A = r["axes"]["A"]
            if "steps" in A:
                for st in A["steps"]:
                    rows.append([name, r["label"], f"step {st['amplitude_deg']:g} deg", f"rise (s) {fmt(st['rise_s'])}, settling (s) {fmt(st['settling_s'])}"])
            else:
                rows.append([name, r["label"], "sine", f"pos MAE {fmt(A['pos_mae_deg'])} deg, pos RMS {fmt(A['pos_rms_deg'])} deg"])
    print("## The Proposed law with the bench gains, friction removed / ideal plant (seed 0)\n")
    table(["scenario copy", "run", "reference", "result"], rows)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--hil", default=os.path.join(ROOT, "target", "release", "hil"))
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--out", default="/tmp/seed-spread")
    a = ap.parse_args()
    os.makedirs(a.out, exist_ok=True)
    seeds = list(range(a.seeds))
    o = lambda n: os.path.join(a.out, n)

    sine = hil(a.hil, "scenarios/paper-sine.json", o("paper-sine.json"), seeds)
    steps = hil(a.hil, "scenarios/paper-steps.json", o("paper-steps.json"), seeds)
    print("## Case 1 (scenarios/paper-sine.json)\n")
    sine_tables(sine, seeds, "Case 1")
    print("## Case 2 (scenarios/paper-steps.json)\n")
    step_tables(steps, seeds, "Case 2")

    with open(os.path.join(ROOT, "scenarios", "paper-sine.json")) as f:
        sc = json.load(f)
    sc = copy.deepcopy(sc)
    sc["name"] = "paper-sine-band-0.01"
    sc["metrics"] = {"convergence_band_deg": 0.01}
    sc["gates"] = []
    with open(o("paper-sine-band-0.01.json"), "w") as f:
        json.dump(sc, f, indent=1)
    band = hil(a.hil, o("paper-sine-band-0.01.json"), o("band-0.01-report.json"), [0])
    print("## Convergence time with a 0.01 deg band (copy of paper-sine.json, seed 0)\n")
    table(["run", "convergence_s, band 0.01 deg"], [[r["label"], fmt(get(r, "convergence_s"))] for r in band["runs"]])

    rep = hil(a.hil, "scenarios/paper-sine.json", o("paper-sine-seed0.json"), [0], trace=o("paper-sine-seed0.csv"))
    proposed_trace(o("paper-sine-seed0.csv"), rep)
    rep = hil(a.hil, "scenarios/paper-steps.json", o("paper-steps-seed0.json"), [0], trace=o("paper-steps-seed0.csv"))
    step_kinematics(o("paper-steps-seed0.csv"), rep)

    pid_saturation(a.hil, o)

    print("## Linear PID checks (stdlib RK4, h = 10 us; no saturation, no disturbance)\n")
    rows = []
    for kd in (5.0, 0.5):
        c = pid_linear(kd, False)
        z = pid_linear(kd, True)
        rows.append([f"{kd:g}", f"{c[0]:.2f}", f"{z[0]:.2f}", f"{z[1]:.3f}", f"{z[2]:.3f}"])
    table(["Kd", "overshoot, continuous (%)", "overshoot, 1 ms ZOH (%)",
           "ZOH: std of theta in [0.4, 0.5] s (unit step)", "ZOH: std in [0.9, 1.0] s"], rows)

    speeds = {}
    for name in ("paper-sine", "paper-steps"):
        speeds[name] = hil(a.hil, f"scenarios/{name}.json", o(f"{name}-speed.json"), [0])
    bs = hil(a.hil, "scenarios/bench-sine.json", o("bench-sine.json"), [0])
    bt = hil(a.hil, "scenarios/bench-steps.json", o("bench-steps.json"), [0])
    tx = hil(a.hil, "scenarios/three-axis-scan.json", o("three-axis-scan.json"), [0])
    speeds.update({"bench-sine": bs, "bench-steps": bt, "three-axis-scan": tx})
    print("## Bench scenarios (physical plant, section 10/11 parameters)\n")
    sine_seed0(bs, "bench-sine")
    step_tables(bt, [0], "bench-steps", spread_table=False)

    proposed_bench_gains(a.hil, o)

    print("## sim_speed_x (seed 0, one run of `hil sim`, no trace)\n")
    rows = []
    for name, r in speeds.items():
        rows.append([name, str(len(r["runs"])), fmt(r["simulated_s"]), fmt(r["wall_s"]), f"{r['sim_speed_x']:.0f}",
                     f"{1e6 * r['wall_s'] / (r['simulated_s'] * 1000):.2f}"])
    table(["scenario", "runs", "simulated (s)", "wall (s)", "sim_speed_x", "wall per 1 ms period (us)"], rows)


if __name__ == "__main__":
    main()
