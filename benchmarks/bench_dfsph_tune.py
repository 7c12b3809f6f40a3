"""DFSPH settings against every accuracy bound of issue 19, one candidate at a time:
``NUMBA_NUM_THREADS=1 OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_dfsph_tune
[--candidate "LABEL:key=value,key=value" ...] [--skip spheric,archimedes] [--no-write]``.

A candidate is a set of ``simulate`` keys over the defaults (``solver: dfsph`` always). Per
candidate:

* Martin & Moyce dam break at 20 and 30 particles across a (``tests/test_sph_physics.py``'s
  ``run_dam_break``, built from the candidate's SimulateConfig): mean front error over
  0.8 <= T <= 3 (bound 5 %), and beside it the error with lethe's gate-release shift
  T + 0.175 (``bench_sph_validation.GATE_T``; not the bound);
* the still tank at 10, 7, 5 mm (``measure_tank``): worst deep slab |p / rho g d - 1|
  (bound 2 %), the top speed;
* SPHERIC test 2, the first 2 s at 2R = 1/22 m (``bench_spheric2`` with ``--config``), in the
  experiment's tank and in SPlisHSPlasH's effective tank (``--peer-tank``): RMS of H2, H3, H4
  (top particle) and the front's arrival at H2, against SPlisHSPlasH DFSPH's, run once and
  reused (``--peer-cache``);
* Archimedes (``bench_rigid_acceptance.archimedes``, boxes of 300 to 900 kg/m^3, 1.5 s):
  immersed fraction by the mass line within +-0.05.

Writes the ``dfsph-tuning`` section of docs/performance.md and docs/dfsph_tuning.png; every row's numbers also go to
stdout as a JSON line (``ROW {...}``; ``--reuse FILE`` redraws the table from such lines, a
later line of a label adding to an earlier one's). Session 7's lines:
benchmarks/data/dfsph_tune_rows.jsonl. ~4 min a candidate at load 4.
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import yaml

from benchmarks._common import DOCS, ROOT, machine, write_section
from benchmarks.bench_sph_validation import FRONT_BOUND, GATE_T, PRESSURE_BOUND, TANK_SPACINGS
from tests.test_sph_physics import front_error, martin_moyce_n2_2, measure_tank, run_dam_break
from vidfluid_cli.config import SimulateConfig
from vidfluid_cli.sph.solver import BlowUp

#: the sweep of the brief: the cubic kernel, alpha stepped between SPHERIC-2's choice (0.1)
#: and the Martin & Moyce front's (1)
DEFAULT_CANDIDATES = [f"cubic a{a:g}:kernel=cubic,artificial_viscosity={a:g}"
                      for a in (0.1, 0.2, 0.3, 0.5)]
#: the peer's SPHERIC-2 run, kept between candidates (it does not depend on them)
PEER_CACHE = Path(tempfile.gettempdir()) / "vidfluid_spheric2_peer_cache"
SPHERIC_SECONDS = 2.0
ARCHIMEDES_BOUND = 0.05
#: start of the run-out, T: the collapse's acceleration is over (the front's speed is near
#: constant in the experiment from T ~ 1.2 on: its Z(T) there is a straight line, dZ/dT =
#: 1.31, within 3 %)
RUNOUT_T = 1.2


def parse_candidate(text: str) -> tuple[str, dict]:
    """``"LABEL:key=value,key=value"`` -> (label, {key: value}) with YAML-typed values;
    ``solver: dfsph`` added."""
    label, _, body = text.partition(":")
    keys = {"solver": "dfsph"}
    for item in filter(None, body.split(",")):
        k, _, v = item.partition("=")
        keys[k.strip()] = yaml.safe_load(v)
    return label.strip(), keys


def config_of(keys: dict) -> SimulateConfig:
    return dataclasses.replace(SimulateConfig(), **keys)


def front_speed(T, Z, ref, lo=RUNOUT_T, hi=3.0) -> float:
    """The run-out's front speed dZ/dT over ``lo`` <= T <= ``hi`` (least squares through the
    experiment's times) over the experiment's own: 1 = the experiment's speed. Independent of
    a shift in time (the gate's release), unlike the front error."""
    m = (ref[:, 0] >= lo) & (ref[:, 0] <= hi)
    t = ref[m, 0]
    return float(np.polyfit(t, np.interp(t, T, Z), 1)[0] / np.polyfit(t, ref[m, 1], 1)[0])


def dam(sc: SimulateConfig) -> dict:
    out = {}
    ref = martin_moyce_n2_2()
    for res in (20, 30):
        t0 = time.process_time()
        T, Z, steps = run_dam_break(resolution=res, sc=sc, stop_on_blowup=True)
        done = T[-1] >= 3.0
        out[f"dam{res}"] = dict(
            error=front_error(T, Z, ref) if done else float("nan"),
            gated=front_error(T + GATE_T, Z, ref) if done else float("nan"),
            speed=front_speed(T, Z, ref) if done else float("nan"),
            blew=None if done else float(T[-1]), substeps=steps,
            cpu_s=time.process_time() - t0, T=T.tolist(), Z=Z.tolist())
        print(f"  dam {res}: {out[f'dam{res}']}", flush=True)
    return out


def tank(sc: SimulateConfig) -> dict:
    out = {}
    for sp in TANK_SPACINGS:
        try:
            r = measure_tank(spacing=sp, width=max(0.05, 8 * sp), sc=sc)
        except BlowUp as e:
            out[f"tank{1e3 * sp:.0f}"] = dict(blew=e.time)
            continue
        ratio = r["ratio"]
        out[f"tank{1e3 * sp:.0f}"] = dict(
            worst=float(np.max(np.abs(ratio - 1))), mean=float(np.mean(ratio) - 1),
            vmax=r["vmax"], vlimit=r["vlimit"], blew=None, substeps=r["substeps"])
        print(f"  tank {1e3 * sp:.0f} mm: {out[f'tank{1e3 * sp:.0f}']}", flush=True)
    return out


def spheric(keys: dict, peer_tank: bool) -> dict:
    """bench_spheric2 with the candidate's config: {'vidfluid': ..., 'SPlisHSPlasH DFSPH': ...}."""
    with tempfile.TemporaryDirectory(prefix="dfsph_tune_") as tmp:
        folder = Path(tmp)
        cfg = folder / "cand.yaml"
        cfg.write_text(yaml.safe_dump({"simulate": keys}))
        cmd = [sys.executable, "-m", "benchmarks.bench_spheric2", "--seconds",
               f"{SPHERIC_SECONDS:g}", "--peer", "--config", str(cfg), "--keep",
               str(folder / "run"), "--peer-cache", str(PEER_CACHE)]
        if peer_tank:
            cmd.append("--peer-tank")
        subprocess.run(cmd, check=True, cwd=ROOT, stdout=subprocess.DEVNULL)
        res = json.loads((folder / "run" / "peer.json").read_text())
    print(f"  spheric (peer tank {peer_tank}): {json.dumps(res)}", flush=True)
    return res


def archimedes_fractions(keys: dict) -> dict:
    from benchmarks.bench_rigid_acceptance import archimedes
    with tempfile.TemporaryDirectory(prefix="dfsph_tune_arch_") as tmp:
        rows = archimedes(Path(tmp), (300, 500, 700, 900), 1.5, keys)
    out = {str(r["rho"]): dict(top=float(r["late"]), mass=float(r["mass"])) for r in rows}
    print(f"  archimedes: {out}", flush=True)
    return out


def row_cells(r: dict) -> list[str]:
    """Markdown cells of one candidate's results (and whether each bound holds)."""
    def mark(ok, text):
        return text if ok else f"**{text}**"
    cells = []
    for res in (20, 30):
        d = r.get(f"dam{res}")
        if d is None:
            cells.append("")
        elif d["blew"] is not None:
            cells.append(f"**blew up T = {d['blew']:.2f}**")
        else:
            cells.append(mark(d["error"] <= FRONT_BOUND, f"{100 * d['error']:.1f} %")
                         + f" ({100 * d['gated']:.1f} %)"
                         + (f", speed {d['speed']:.2f}" if "speed" in d else ""))
    for sp in TANK_SPACINGS:
        t = r.get(f"tank{1e3 * sp:.0f}")
        if t is None:
            cells.append("")
        elif t["blew"] is not None:
            cells.append(f"**blew up t = {t['blew']:.2f} s**")
        else:
            cells.append(mark(t["worst"] <= PRESSURE_BOUND and t["vmax"] < t["vlimit"],
                              f"{100 * t['worst']:.2f} %, {t['vmax']:.3f} m/s"))
    for key in ("spheric", "spheric_peer_tank"):
        s = r.get(key)
        if s is None:
            cells.append("")
            continue
        v, q = s["vidfluid"], s["SPlisHSPlasH DFSPH"]
        # the kernel-summed depth is what a wave gauge reads (bench_spheric2); the top particle
        # also counts single drops over the probe
        cell = []
        for n in ("H2", "H3", "H4"):
            cell.append(mark(v[n + " volume"] <= q[n + " volume"], f"{v[n + ' volume']:.3f}")
                        + f" ({v[n]:.3f})")
        cells.append(" / ".join(cell) + ", "
                     + mark(v["arrival"] <= q["arrival"] + 1e-9, f"{v['arrival']:.2f} s"))
    a = r.get("archimedes")
    if a is None:
        cells.append("")
    else:
        worst = max(abs(x["mass"] - int(k) / 1000) for k, x in a.items())
        cells.append(mark(worst <= ARCHIMEDES_BOUND, f"worst {worst:.3f}"))
    return cells


def table(rows: list[dict], load: float | str) -> list[str]:
    peer = next((r[k]["SPlisHSPlasH DFSPH"] for r in rows for k in ("spheric", "spheric_peer_tank")
                 if k in r), None)
    lines = [
        f"Measured on: {machine()}, NUMBA_NUM_THREADS="
        f"{os.environ.get('NUMBA_NUM_THREADS', 'all')}, OMP_NUM_THREADS="
        f"{os.environ.get('OMP_NUM_THREADS', 'all')}, "
        + (f"load average {load:.1f} at the start" if isinstance(load, float) else load)
        + " (the machine shared with other sessions). Command: `NUMBA_NUM_THREADS=1 "
        "OMP_NUM_THREADS=1 .venv/bin/python -m benchmarks.bench_dfsph_tune` with the "
        "candidates below (`--candidate \"LABEL:key=value,...\"`, `simulate.solver: dfsph` and "
        "the rest at the defaults).", "",
        "Issue 19's accuracy bounds for DFSPH settings. Dam break (Martin & Moyce n^2 = 2): "
        f"mean front error over 0.8 <= T <= 3, bound {100 * FRONT_BOUND:g} % (in brackets, "
        f"with lethe's gate-release shift T + {GATE_T:g}, not the bound), and the run-out's front "
        f"speed dZ/dT over {RUNOUT_T:g} <= T <= 3 over the experiment's (1 = its speed; not a "
        "bound). Tank: worst deep "
        f"slab |p / rho g d - 1| (bound {100 * PRESSURE_BOUND:g} %) and the top speed (limit "
        "0.05 sqrt(gH) = 0.049 m/s). SPHERIC test 2 (2R = 1/22 m, first 2 s): RMS of H2 / H3 "
        "/ H4 against the experiment, m, by the kernel-summed depth (what a gauge reads; the "
        "top particle in brackets), and the front's arrival at H2 (50 fps frames); bound: "
        "each depth no larger, the front no later, than SPlisHSPlasH DFSPH's"
        + (f" ({peer['H2 volume']:.3f} ({peer['H2']:.3f}) / {peer['H3 volume']:.3f} "
           f"({peer['H3']:.3f}) / {peer['H4 volume']:.3f} ({peer['H4']:.3f}) m, "
           f"{peer['arrival']:.2f} s, the same run for both tanks)" if peer else "")
        + ". Archimedes: worst |immersed fraction - rho / rho0| by the mass line, boxes 300 to "
        f"900 kg/m³, bound {ARCHIMEDES_BOUND:g}. **Bold**: the bound fails.", "",
        "| candidate | dam 20 across | dam 30 across | tank 10 mm | tank 7 mm | tank 5 mm | "
        "SPHERIC-2 (experiment's tank) | SPHERIC-2 (peer's tank) | Archimedes |",
        "|---" * 9 + "|"]
    for r in rows:
        lines.append(f"| {r['label']} (`{r['keys_text']}`) | " + " | ".join(row_cells(r)) + " |")
    return lines


def _kept(x, y):
    """(x, y) without the points where y is NaN (a row that did not run that scene)."""
    k = np.isfinite(np.asarray(y, dtype=float))
    return np.asarray(x)[k], np.asarray(y, dtype=float)[k]


def chart(rows: list[dict], path: Path) -> None:
    """docs/dfsph_tuning.png: the bounds against alpha for the cubic-spline rows (front, tank,
    SPHERIC-2's H2 and H3), and the front Z(T) of a low and a high alpha beside the experiment."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    sweep = sorted((r for r in rows if set(r["keys"]) == {"solver", "kernel", "artificial_viscosity"}
                    and r["keys"]["kernel"] == "cubic"),
                   key=lambda r: r["keys"]["artificial_viscosity"])
    al = [r["keys"]["artificial_viscosity"] for r in sweep]
    fig, ax = plt.subplots(2, 2, figsize=(10, 7.5))
    a = ax[0, 0]
    for res, c in ((20, "C0"), (30, "C1")):
        e = [100 * min(r[f"dam{res}"]["error"], 0.2) if f"dam{res}" in r else np.nan for r in sweep]
        g = [100 * min(r[f"dam{res}"]["gated"], 0.2) if f"dam{res}" in r else np.nan
             for r in sweep]
        a.plot(*_kept(al, e), "o-", color=c, label=f"{res} across a (capped at 20 %)")
        a.plot(*_kept(al, g), "s:", color=c, alpha=0.6,
               label=f"{res} across, gate time T + {GATE_T:g}")
    a.axhline(100 * FRONT_BOUND, color="red", ls="--", lw=0.8, label="bound 5 %")
    a.set_title("Martin & Moyce front error (0.8 <= T <= 3)", fontsize=9)
    a.set_ylabel("%")
    a = ax[0, 1]
    for sp, c in zip(TANK_SPACINGS, ("C0", "C1", "C2")):
        key = f"tank{1e3 * sp:.0f}"
        w = [100 * r[key]["worst"] if key in r and r[key]["blew"] is None else np.nan
             for r in sweep]
        a.plot(*_kept(al, w), "o-", color=c, label=f"tank {1e3 * sp:.0f} mm")
    a.axhline(100 * PRESSURE_BOUND, color="red", ls="--", lw=0.8, label="bound 2 %")
    a.set_title("still tank, worst deep slab |p / rho g d - 1|", fontsize=9)
    a.set_ylabel("%")
    a = ax[1, 0]
    peer = None
    for key, ls, name in (("spheric", "-", "experiment's tank"),
                          ("spheric_peer_tank", "--", "peer's tank")):
        for g, c in (("H2", "C0"), ("H3", "C1")):
            v = [r[key]["vidfluid"][g + " volume"] if key in r else np.nan for r in sweep]
            a.plot(*_kept(al, v), "o" + ls, color=c, label=f"{g}, {name}")
            peer = next((r[key]["SPlisHSPlasH DFSPH"] for r in sweep if key in r), peer)
    if peer:
        for g, c in (("H2", "C0"), ("H3", "C1")):
            a.axhline(peer[g + " volume"], color=c, ls=":", lw=1,
                      label=f"SPlisHSPlasH DFSPH {g} (the bound)")
    a.set_title("SPHERIC test 2, RMS of the kernel-summed depth, first 2 s", fontsize=9)
    a.set_ylabel("m")
    for a in (ax[0, 0], ax[0, 1], ax[1, 0]):
        a.set_xlabel("artificial_viscosity alpha (dfsph, cubic spline)")
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    a = ax[1, 1]
    ref = martin_moyce_n2_2()
    a.plot(ref[:, 0], ref[:, 1], "ko", label="Martin & Moyce 1952 (n² = 2)")
    for r in sweep + [x for x in rows if x["keys"].get("solver") == "wcsph"]:
        d = r.get("dam20")
        if d is None or "T" not in d or r["label"] not in (sweep[0]["label"], "cubic a0.1",
                                                            "cubic a1") and \
                r["keys"].get("solver") != "wcsph":
            continue
        a.plot(d["T"], d["Z"], "-", label=f"{r['label']} (20 across)")
    a.axvspan(RUNOUT_T, 3.0, color="0.9", label="run-out (speed column)")
    a.set_xlabel("T = t sqrt(2g/a)")
    a.set_ylabel("Z = front / a")
    a.set_xlim(0, 3.2)
    a.set_ylim(0.9, 4.2)
    a.grid(alpha=0.3)
    a.legend(fontsize=7)
    a.set_title("front Z(T): the lead is made before T ~ 1.2", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--candidate", action="append", default=None,
                    help='"LABEL:key=value,..." (simulate keys; repeatable)')
    ap.add_argument("--skip", default="", help="comma list of dam,tank,spheric,archimedes")
    ap.add_argument("--reuse", type=Path, default=None,
                    help="JSON lines of an earlier run's stdout: redraw their table")
    ap.add_argument("--load-note", default=None,
                    help="with --reuse: the load the reused rows ran at (for the header)")
    ap.add_argument("--no-write", action="store_true")
    args = ap.parse_args()
    load = os.getloadavg()[0]
    if args.reuse:
        load = (f"rows redrawn from {args.reuse.name} (`--reuse`), measured at "
                f"{args.load_note or 'an unrecorded load'}")
    skip = set(filter(None, args.skip.split(",")))
    rows = []
    if args.reuse:
        rows = [json.loads(ln[len("ROW "):]) for ln in args.reuse.read_text().splitlines()
                if ln.startswith("ROW ")]
    merged = {}
    for r in rows:   # a later line of the same label adds to (replaces) an earlier one's
        merged.setdefault(r["label"], {}).update(r)
    rows = list(merged.values())
    for text in args.candidate or ([] if args.reuse else DEFAULT_CANDIDATES):
        label, keys = parse_candidate(text)
        sc = config_of(keys)
        print(f"candidate {label}: {keys}", flush=True)
        r = dict(label=label, keys=keys,
                 keys_text=", ".join(f"{k}: {v}" for k, v in keys.items()))
        if "dam" not in skip:
            r.update(dam(sc))
        if "tank" not in skip:
            r.update(tank(sc))
        if "spheric" not in skip:
            r["spheric"] = spheric(keys, False)
            r["spheric_peer_tank"] = spheric(keys, True)
        if "archimedes" not in skip:
            r["archimedes"] = archimedes_fractions(keys)
        print("ROW " + json.dumps(r), flush=True)
        rows.append(r)
    lines = table(rows, load)
    print("\n".join(lines))
    if not args.no_write:
        chart(rows, DOCS / "dfsph_tuning.png")
        lines += ["", "![DFSPH settings against the bounds](dfsph_tuning.png)"]
        write_section("dfsph-tuning", "\n".join(lines))


if __name__ == "__main__":
    main()
