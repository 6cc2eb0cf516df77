"""The Markov baseline's own diagnostics: how trials end, how often a fresh
heap state's grasp succeeds per gripper, and the planner's calibration curve
per gripper kind.

- :func:`end_reason_counts` -- trials per end reason (cleared, no grasp,
  max failures) with the objects left, per environment and policy;
- :func:`fresh_state_success` -- success of the attempts made on a fresh heap
  state (a trial's first attempt, or the one after a success), per gripper:
  Dex-Net 4.0's published reliability is the number to hold it against,
  since whole-trial reliability also counts the deterministic retries after a
  failure;
- :func:`calibration_figure` -- the shipped per-kind success-probability map
  (:mod:`sfo_repro.planner.calibration`) over its labelled grasps' binned
  success rates.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

#: The end reasons of :func:`sfo_repro.run.trial.run_trial`, in the paper's order (a), (b), (c).
END_REASONS = ("cleared", "no_grasp", "max_failures")


def _trials(log: pd.DataFrame) -> pd.DataFrame:
    """One row per (env, policy, trial): its end reason, objects and picks."""
    df = log.sort_values(["env", "policy", "trial", "attempt"])
    g = df.groupby(["env", "policy", "trial"], sort=False)
    out = g.agg(end_reason=("end_reason", "last"), n_objects=("n_objects", "first"), picks=("success", "sum")).reset_index()
    out["left"] = out["n_objects"] - out["picks"]
    return out


def end_reason_counts(log: pd.DataFrame) -> pd.DataFrame:
    """Per environment, policy and end reason: ``trials``, their ``share`` of
    the group's trials and the mean objects ``left`` in the bin.

    log : an attempt log (one row per attempt; the trial's last row carries
        ``end_reason``). A trial without attempts is not in the log and not
        counted.
    """
    t = _trials(log)
    rows = []
    for (env, policy), grp in t.groupby(["env", "policy"], sort=False):
        for reason in END_REASONS + tuple(sorted(set(grp["end_reason"].dropna()) - set(END_REASONS))):
            sel = grp[grp["end_reason"] == reason]
            rows.append({"env": env, "policy": policy, "end_reason": reason, "trials": int(len(sel)),
                         "share": len(sel) / len(grp), "left": float(sel["left"].mean()) if len(sel) else float("nan")})
    return pd.DataFrame(rows, columns=["env", "policy", "end_reason", "trials", "share", "left"])


def fresh_state_success(log: pd.DataFrame) -> pd.DataFrame:
    """Per environment, policy and gripper: ``attempts`` made on a fresh heap
    state (attempt 1, or right after a success) and their ``success`` rate,
    with a gripper ``"all"`` row per group."""
    from sfo_repro.metrics import fresh_state_attempts

    fresh = fresh_state_attempts(log)
    rows = []
    for (env, policy), grp in fresh.groupby(["env", "policy"], sort=False):
        for gripper, sel in [("all", grp), *grp.groupby("gripper")]:
            rows.append({"env": env, "policy": policy, "gripper": gripper, "attempts": int(len(sel)),
                         "success": float(sel["success"].mean())})
    return pd.DataFrame(rows, columns=["env", "policy", "gripper", "attempts", "success"])


def calibration_figure(record: dict | None = None):
    """Calibration curve per gripper kind: the labelled grasps' success rate
    per bin of analytic quality (dots, with their count) and the fitted map
    (line). ``record`` : a calibration record (default: the shipped one)."""
    from sfo_repro.planner.calibration import Platt, load_calibration

    record = load_calibration().record if record is None else record
    kinds = sorted(record["maps"])
    fig, axes = plt.subplots(1, len(kinds), figsize=(4.2 * len(kinds), 3.6), squeeze=False)
    q = np.linspace(0, 1, 101)
    for ax, kind in zip(axes[0], kinds):
        m = record["maps"][kind]
        table = [b for b in m["table"] if b["n"] > 0]
        mid = [(b["lo"] + b["hi"]) / 2 for b in table]
        rate = [b["successes"] / b["n"] for b in table]
        ax.plot([0, 1], [0, 1], color="0.8", lw=1, ls="--")
        ax.plot(q, Platt(m["a"], m["b"])(q), color="C0", label=f"map: a={m['a']:.2f}, b={m['b']:.2f}")
        ax.scatter(mid, rate, color="C1", zorder=3, label="labelled success rate")
        for x, y, b in zip(mid, rate, table):
            ax.annotate(str(b["n"]), (x, y), textcoords="offset points", xytext=(0, 6), ha="center", fontsize=7)
        ax.set_xlim(0, 1)
        ax.set_ylim(0, 1.05)
        ax.set_xlabel("analytic quality")
        ax.set_ylabel("success probability")
        ax.set_title(f"{kind} ({m['n']} labels)")
        ax.legend(loc="lower right", fontsize=7)
    fig.suptitle(f"Planner calibration on {record.get('env', '?')} heaps (seed {record.get('seed', '?')}, "
                 f"{record.get('heaps', '?')} heaps)", fontsize=9)
    fig.tight_layout()
    return fig
