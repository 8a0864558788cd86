"""What the twin's divergence checks say on a campaign's samples (docs/simulation.md
"Divergence: what the twin calls diverged"). Not a test: a measurement, run by hand.

``python -m tests.divergence_study --config campaign.yaml [--gaits 1,10] [--samples 0,3]
[--engines pybullet,mujoco] [--dt 1,0.5] [--stiffness 99000] --out rows.csv``;
``python -m tests.divergence_study --table rows.csv [--gaits 1]``: the Markdown table of
docs/simulation.md (one row per case where a check tripped).

Every trial runs as the local campaign engine runs it (``TwinBackend`` +
``run_trial`` with the campaign's executor settings, the samples of
``plan_robustness``), with the divergence check *observing*: it records when the old
fixed 10 J bound and the current criterion (``Physics.divergence``) would have
tripped, and the trial goes on (only a non-finite state or MuJoCo's own bad-state reset
ends it), so a row says whether the kinetic energy kept growing after the old trip.
``--dt 0.5`` runs each trial again at half the step the twin takes (``time_step`` set
to half of ``SimConfig.step_size``). ``--stiffness K``: one design configuration with
that tendon stiffness instead of the campaign's samples.
"""
from __future__ import annotations

import argparse
import csv
import math
import time

import numpy as np

OLD_LIMIT = 10.0  #: the fixed bound this replaces [J]

FIELDS = ("case", "gait", "engine", "step_ms", "limit_ms", "stiffness", "node_mass_g",
          "prestress", "slope_deg", "mass_kg", "outcome", "old_trip_t", "old_trip_phase",
          "old_trip_ke", "old_trip_speed", "ke_growth_after", "max_ke", "max_speed",
          "max_box_w", "max_ratio", "new_trip_t", "new_trip", "reason")


class Recorder:
    """What the observing check saw during one trial."""

    def __init__(self):
        self.phase = "configure"
        self.old = None  # (t, phase, ke, max node speed)
        self.new = None  # (t, why)
        self.after: list[float] = []
        self.max_ke = self.max_speed = self.max_box_w = self.max_ratio = 0.0


REC = Recorder()


def observing_check(self) -> None:
    """Physics._check_diverged, recording instead of raising (but for a non-finite state)."""
    from tensegrity_sim.engine import PhysicsError

    finite = all(np.all(np.isfinite(a)) for a in (self.P, self.V, self.W))
    ke = self.kinetic_energy() if finite else math.inf
    speed = float(np.max(np.linalg.norm(self.V, axis=1))) if finite else math.inf
    REC.max_ke, REC.max_speed = max(REC.max_ke, ke), max(REC.max_speed, speed)
    if self._box is not None and finite:
        REC.max_box_w = max(REC.max_box_w, float(np.linalg.norm(self.box_ang)))
    if finite:
        g = self._gravity if getattr(self, "_ground", True) else np.zeros(3)
        fall = max(0.0, float((self.center_of_mass() - self._energy_origin) @ g))
        # the kinetic energy over what the robot can supply (the check trips above
        # DIVERGED_MARGIN)
        REC.max_ratio = max(REC.max_ratio, ke / (self._energy_scale + self._total_mass * fall))
    if REC.old is None and not ke <= OLD_LIMIT:
        REC.old = (self.time, REC.phase, ke, speed)
    elif REC.old is not None:
        REC.after.append(ke)
    why = self.divergence()
    if why is not None and REC.new is None:
        REC.new = (self.time, why)
    if not finite:
        raise PhysicsError("the simulation diverged (non-finite state)")


def run_case(values: dict, engine: str, gait, executor, dt_factor: float = 1.0) -> dict:
    from tensegrity_eval.trial.backend import TwinBackend
    from tensegrity_eval.trial.run import Trial, run_trial
    from tensegrity_sim.config import SimConfig
    from tensegrity_sim.divergence import largest_stable_step
    from tensegrity_sim.twin import make_twin

    global REC
    REC = Recorder()
    v = dict(values)
    config = SimConfig(physics=engine).with_values(v)
    if dt_factor != 1.0:  # one step of that size (whole fraction of the largest: none)
        v["mujoco_time_step" if engine == "mujoco" else "time_step"] = config.step_size * dt_factor
        config = config.with_values(v)
    twin = make_twin(SimConfig(physics=engine))
    backend = TwinBackend(twin)
    reset = backend.reset

    def observed_reset():
        REC.phase = "place"
        out = reset()
        REC.phase = "gait"
        return out

    backend.reset = observed_reset  # type: ignore[method-assign]
    result = run_trial(Trial(gait, v), backend, executor)
    twin.close()
    old, new = REC.old, REC.new
    return dict(
        engine=engine, gait=gait.gait_id, step_ms=config.step_size * 1e3,
        limit_ms=largest_stable_step(config) * 1e3, stiffness=config.tendon_stiffness,
        node_mass_g=config.equivalent_node_mass * 1e3, prestress=config.initial_prestress,
        slope_deg=math.degrees(config.slope), mass_kg=config.total_mass,
        outcome=result.outcome, reason=result.reason[:100],
        old_trip_t=old[0] if old else "", old_trip_phase=old[1] if old else "",
        old_trip_ke=old[2] if old else "", old_trip_speed=old[3] if old else "",
        ke_growth_after=(max(REC.after) / old[2]) if old and REC.after else "",
        max_ke=REC.max_ke, max_speed=REC.max_speed, max_box_w=REC.max_box_w,
        max_ratio=REC.max_ratio, new_trip_t=new[0] if new else "",
        new_trip=new[1][:100] if new else "")


def _cell(r: dict) -> str:
    """One engine's run: the old check's trip (KE, fastest node, time, phase), how much
    the KE grew after it, the current check's trip."""
    if r["old_trip_ke"]:
        after = (f"x{float(r['ke_growth_after']):.2g}" if r["ke_growth_after"] else
                 "reset by MuJoCo")
        old = (f"{float(r['old_trip_ke']):.3g} J, {float(r['old_trip_speed']):.2g} m/s at "
               f"{float(r['old_trip_t']):.2f} s ({r['old_trip_phase']}), then {after}")
    elif r["reason"].startswith("physics diverged") and not r["new_trip"]:
        old = "MuJoCo reset (KE < 10 J)"
    else:
        old = "-"
    new = r["new_trip"] or (r["reason"] if r["reason"].startswith("physics diverged") else "")
    if "clamp" in new:
        new = "clamp"
    elif "kinetic energy" in new:
        new = "energy"
    elif "MuJoCo" in new or "unstable" in new or "bad " in new:
        new = "MuJoCo reset"
    elif "non-finite" in new:
        new = "NaN"
    when = f" {float(r['new_trip_t']):.2f} s" if r["new_trip_t"] else ""
    return f"{old}; {new + when if new else '-'}"


def _half(r: dict) -> str:
    old = "old" if r["old_trip_ke"] or (r["reason"].startswith("physics diverged")
                                         and not r["new_trip"]) else ""
    new = "new" if r["new_trip"] or r["reason"].startswith("physics diverged") else ""
    return " + ".join(x for x in (old, new) if x) or "none"


#: Steps from this fraction of the limit on are the cables' instability (step_stability).
_NEAR = 0.95


def verdict(runs: list[dict]) -> str:
    """What tripped the checks of one case (both engines, both steps), by the rule of
    docs/simulation.md: a step from 0.95 x the cables' stability limit on; a slope of 15
    deg or more with the old check tripping after the first second of placement on a
    moving robot (a run-away); MuJoCo's reset with under 10 J; a snap otherwise."""
    r = runs[0]
    if float(r["step_ms"]) >= _NEAR * float(r["limit_ms"]):
        return "**true**: step at or beyond the limit"
    if float(r["slope_deg"]) >= 15.0 and any(
            x["old_trip_t"] and float(x["old_trip_t"]) >= 3.0 for x in runs):
        return "run-away: physical, then numerical at speed"
    if all(not x["old_trip_ke"] for x in runs):
        return "**true**: MuJoCo's solver"
    return "**false alarm**: physical snap"


def table(path: str, gaits: list[str]) -> str:
    """The Markdown table of a study's rows: per case (and gait) where a check tripped,
    each engine at the twin's step and at half of it."""
    rows = list(csv.DictReader(open(path)))
    runs: dict[tuple[str, str], dict[str, list[dict]]] = {}
    for r in rows:
        if r["gait"] in gaits:
            runs.setdefault((r["case"], r["gait"]), {}).setdefault(r["engine"], []).append(r)
    out = ["| case | k [N/m], node [g], slope [deg] | step / limit [ms] | PyBullet: old check "
           "(KE, fastest node, when), KE after; new check | half step | MuJoCo: the same | "
           "half step | verdict |", "|---|---|---|---|---|---|---|---|"]
    for (case, gait), engines in runs.items():
        every = [r for rs in engines.values() for r in rs]
        if not any(r["old_trip_ke"] or r["new_trip"] or r["reason"].startswith("physics diverged")
                   for r in every):
            continue
        r0 = every[0]
        cells = []
        for engine in ("pybullet", "mujoco"):
            rs = engines.get(engine, [])
            cells += [_cell(rs[0]) if rs else "", _half(rs[1]) if len(rs) > 1 else ""]
        out.append(f"| {case}{'' if len(gaits) == 1 else ' g' + gait} | "
                   f"{float(r0['stiffness']):.0f}, {float(r0['node_mass_g']):.0f}, "
                   f"{float(r0['slope_deg']):.0f} | {float(r0['step_ms']):.3g} / "
                   f"{float(r0['limit_ms']):.3g} | " + " | ".join(cells) + f" | {verdict(every)} |")
    return "\n".join(out)


def main(argv: list[str] | None = None) -> None:
    from tensegrity_eval.campaigns.loading import load_config
    from tensegrity_eval.campaigns.analyses import plan
    from tensegrity_eval.campaigns.plans import trial_values
    from tensegrity_sim.engine import Physics

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", help="campaign config (robustness)")
    ap.add_argument("--gaits", default="1,10")
    ap.add_argument("--samples", default="", help="sample indices (default: all)")
    ap.add_argument("--engines", default="pybullet,mujoco")
    ap.add_argument("--dt", default="1", help="step factors, e.g. 1,0.5")
    ap.add_argument("--stiffness", type=float, default=0.0)
    ap.add_argument("--out")
    ap.add_argument("--table", help="print the Markdown table of this study's CSV")
    a = ap.parse_args(argv)
    if a.table:
        print(table(a.table, a.gaits.split(",")))
        return
    if not a.out:
        ap.error("--out is required to run a study")
    Physics._check_diverged = observing_check  # type: ignore[method-assign]
    config = load_config("robustness", a.config)
    gait_ids = [int(g) for g in a.gaits.split(",")]
    gaits = {g.gait_id: g for g in config.gaits}
    cases = []
    if a.stiffness:
        cases = [(f"k{a.stiffness:g}", {"tendon_stiffness": a.stiffness,
                                         "start_face": gaits[g].start_face}, gaits[g])
                 for g in gait_ids]
    else:
        want = {int(s) for s in a.samples.split(",")} if a.samples else None
        cases = [(str(s.sample), trial_values(s, config), s.gait) for s in plan(config)
                 if s.gait.gait_id in gait_ids and (want is None or s.sample in want)]
    with open(a.out, "w", newline="") as fh:
        out = csv.DictWriter(fh, FIELDS)
        out.writeheader()
        for name, values, gait in cases:
            for engine in a.engines.split(","):
                for f in (float(x) for x in a.dt.split(",")):
                    t0 = time.perf_counter()
                    row = {"case": name, **run_case(values, engine, gait, config.executor, f)}
                    out.writerow({k: (f"{v:.4g}" if isinstance(v, float) else v)
                                  for k, v in row.items()})
                    fh.flush()
                    print(name, engine, f"{row['step_ms']:.3g} ms", row["outcome"],
                          f"old {row['old_trip_ke'] or '-'}", f"new {row['new_trip'] or '-'}",
                          f"{time.perf_counter() - t0:.1f} s", flush=True)


if __name__ == "__main__":
    main()
