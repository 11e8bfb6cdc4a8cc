"""Figures (PNG, matplotlib) and markdown tables of the evaluations.

matplotlib is imported when a report is written (it is a ``dev`` extra, not a runtime need),
with the non-interactive Agg backend.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from robot_agent.door_state import DoorState
from robot_agent.eval_door import DoorEvaluation, summary
from robot_agent.eval_radish import RadishEvaluation, radish_summary

__all__ = ["write_door_report", "write_radish_report"]

_STATES = list(DoorState)


def _pyplot() -> Any:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError as exc:  # pragma: no cover - matplotlib is a dev dependency
        raise RuntimeError("writing reports needs matplotlib: pip install -e .[dev]") from exc
    return plt


def _door_axis(ax: Any, e: DoorEvaluation) -> Any:
    twin = ax.twinx()
    twin.fill_between(e.t, e.fraction, color="0.85", step="mid", zorder=0)
    twin.set_ylabel("door open fraction (truth)")
    twin.set_ylim(0, 1.05)
    ax.set_zorder(twin.get_zorder() + 1)
    ax.patch.set_visible(False)
    ax.set_xlabel("time (s)")
    return twin


def write_door_report(e: DoorEvaluation, out: Path) -> list[Path]:
    """Figures 9-12 and ``door-evaluation.md`` in `out`; returns the files written."""
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    files = []

    fig, ax = plt.subplots(figsize=(8, 3.5))
    _door_axis(ax, e)
    ax.plot(e.t, e.active_points, "b.-", label="active points (ours)")
    ax.axhline(760, color="r", ls="--", lw=1, label="paper, door closed (~760)")
    ax.axhline(790, color="g", ls="--", lw=1, label="paper, door open (~790)")
    ax.set_ylabel(f"active points of {e.scan_points.max()} returns")
    ax.legend(loc="lower right", fontsize=8)
    ax.set_title("Active (matched) scan points at WP-E1 over a door cycle (paper Fig. 9)")
    files.append(_save(fig, out / "fig09-active-points.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    _door_axis(ax, e)
    ax.plot(e.t, e.mean_inlier_m * 1000, "m.-")
    ax.set_ylabel("mean inlier distance (mm)")
    ax.set_title("Mean distance of the active points to the map (paper Fig. 10)")
    files.append(_save(fig, out / "fig10-inlier-distance.png"))

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    deltas = [
        (e.pose[:, 0] - e.truth_pose[0]) * 1000,
        (e.pose[:, 1] - e.truth_pose[1]) * 1000,
        np.rad2deg(np.angle(np.exp(1j * (e.pose[:, 2] - e.truth_pose[2])))),
    ]
    for ax, delta, label, limit in zip(
        axes, deltas, ("x (mm)", "y (mm)", "theta (deg)"), (50, 50, 0.5), strict=True
    ):
        _door_axis(ax, e)
        ax.plot(e.t, delta, "k.-")
        ax.axhspan(-limit, limit, color="g", alpha=0.08, label="paper: < 50 mm, < 0.5 deg")
        ax.set_ylabel(f"{label} - truth")
    axes[0].legend(loc="upper right", fontsize=8)
    axes[0].set_title("ICP pose at WP-E1 against the truth over a door cycle (paper Fig. 11)")
    files.append(_save(fig, out / "fig11-pose-variation.png"))

    files.append(_door_snapshots(plt, e, out / "fig12-door-states.png"))

    fig, ax = plt.subplots(figsize=(8, 3))
    index = {s: i for i, s in enumerate(_STATES)}
    ax.step(e.t, [index[s] for s in e.truth_state], "g-", where="mid", lw=3, label="truth")
    ax.plot(e.t, [index[s] for s in e.raw_state], "r.", ms=4, label="per scan")
    deb = [np.nan if s is None else index[s] for s in e.debounced_state]
    ax.step(e.t, deb, "k-", where="mid", lw=1, label="debounced (3 scans)")
    ax.set_yticks(range(len(_STATES)), [s.value for s in _STATES])
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=8)
    ax.set_title("Door state at WP-E1 (paper Section 4.2)")
    files.append(_save(fig, out / "door-state-timeline.png"))

    files.append(_write(out / "door-evaluation.md", door_table(e)))
    return files


def _door_snapshots(plt: Any, e: DoorEvaluation, path: Path) -> Path:
    elevator = e.scene.elevator(e.elevator_id)
    fig, axes = plt.subplots(1, 4, figsize=(14, 4))
    centre = elevator.door_centre
    near = np.all(np.abs(e.map_points - centre) < 2.2, axis=1)
    for ax, state in zip(axes, _STATES, strict=True):
        ax.plot(*e.map_points[near].T, ".", color="tab:blue", ms=1.5)
        scan = e.snapshots.get(state)
        counts: np.ndarray = np.zeros(3)
        if scan is not None:
            shown = np.all(np.abs(scan - centre) < 2.2, axis=1)
            ax.plot(*scan[shown].T, ".", color="r", ms=2.5)
            counts = elevator.door_rectangles.counts(scan)
        for corners, count in zip(elevator.door_rectangles.corners(), counts, strict=True):
            ring = np.vstack((corners, corners[:1]))
            ax.fill(*ring.T, color="r" if count >= 2 else "g", alpha=0.35)
        ax.plot(*e.truth_pose[:2], "o", color="darkred")
        ax.set_title(f"{state.value}" + ("" if scan is not None else " (not seen)"))
        ax.set_aspect("equal")
        ax.set_xlim(centre[0] - 2.2, centre[0] + 2.2)
        ax.set_ylim(centre[1] - 2.2, centre[1] + 2.2)
    fig.suptitle("Door detection rectangles: red with scan points, green empty (paper Fig. 12)")
    return _save(fig, path)


def door_table(e: DoorEvaluation) -> str:
    s = summary(e)
    rows = [
        (
            "active points, door closed",
            "~760 of 1081",
            f"{s['active_closed']:.0f} of 1081 ({s['valid_closed']:.0f} returns)",
        ),
        (
            "active points, door open",
            "~790 of 1081",
            f"{s['active_open']:.0f} of 1081 ({s['valid_open']:.0f} returns)",
        ),
        (
            "mean inlier distance, closed / open",
            "falls when open (Fig. 10)",
            f"{s['inlier_closed_mm']:.1f} / {s['inlier_open_mm']:.1f} mm",
        ),
        (
            "position: max error / range over the cycle",
            "< 50 mm",
            f"{s['position_max_error_mm']:.1f} / {s['position_range_mm']:.1f} mm",
        ),
        (
            "heading: max error / range over the cycle",
            "< 0.5 deg",
            f"{s['heading_max_error_deg']:.2f} / {s['heading_range_deg']:.2f} deg",
        ),
        (
            "same, ICP leaving the door zone out (used for the door state)",
            "-",
            f"{s['masked_position_max_error_mm']:.1f} mm, "
            f"{s['masked_heading_max_error_deg']:.2f} deg",
        ),
        (
            "scans flagged lost (reasons)",
            "-",
            f"{s['lost_scans']:.0f} of {s['scans']:.0f} ({', '.join(e.lost_reasons) or 'none'})",
        ),
        ("door state per scan = truth", "-", f"{100 * s['raw_right']:.1f} %"),
        (
            "debounced state = truth, settled scans",
            "all experiments right",
            f"{100 * s['debounced_right_settled']:.1f} %",
        ),
        (
            "debounced state = truth within the 3-scan lag",
            "-",
            f"{100 * s['debounced_right_within_lag']:.1f} %",
        ),
    ]
    lines = [
        "# Door cycle at WP-E1 (paper Sections 4.1, 4.2), simulated",
        "",
        f"{s['scans']:.0f} scans at 10 Hz of a simulated Hokuyo UTM-30LX; the door closed, "
        "opening, open, closing, closed. ICP from the previous estimate; map built with the "
        "doors open (as in the paper). Active points: within the final 0.1 m gate.",
        "",
        "| quantity | paper | ours |",
        "|---|---|---|",
        *(f"| {a} | {b} | {c} |" for a, b, c in rows),
        "",
    ]
    return "\n".join(lines)


def write_radish_report(e: RadishEvaluation, out: Path, log_name: str) -> list[Path]:
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    files = []
    fig, axes = plt.subplots(1, 3, figsize=(15, 4.5))
    axes[0].plot(*e.point_map.points_in_map.T, ",", color="tab:blue")
    axes[0].plot(*e.reference[:, :2].T, "-", color="0.6", lw=0.5)
    axes[0].plot(*e.estimate[~e.ok, :2].T, "rx", ms=4, label="flagged (not ok)")
    axes[0].set_aspect("equal")
    axes[0].legend(fontsize=8)
    axes[0].set_title("map (even scans) and the localised odd scans")
    pos = np.sort(e.position_error_m[e.ok] * 1000)
    head = np.sort(np.rad2deg(e.heading_error_rad[e.ok]))
    cdf = np.arange(1, pos.size + 1) / max(1, pos.size)
    axes[1].plot(pos, cdf)
    axes[1].set_xscale("log")
    axes[1].set_xlabel("position disagreement with the SLAM pose (mm)")
    axes[1].set_ylabel("fraction of ok scans")
    axes[2].plot(head, cdf)
    axes[2].set_xscale("log")
    axes[2].set_xlabel("heading disagreement with the SLAM pose (deg)")
    fig.suptitle(f"{log_name}: ICP against a map of the corrected poses (not survey truth)")
    files.append(_save(fig, out / "radish-errors.png"))
    s = radish_summary(e)
    reasons = ", ".join(f"{k}: {v}" for k, v in sorted(e.reasons.items()))
    lines = [
        f"# Real-data check: {log_name}",
        "",
        "Map: even-numbered scans at their corrected poses, voxel "
        f"{e.point_map.resolution_m} m ({s['map_points']:.0f} points). Localised: "
        f"{s['scans']:.0f} odd-numbered scans (not in the map), from the corrected pose "
        f"perturbed by N(0, {e.perturbation[0]} m) per axis and N(0, "
        f"{np.rad2deg(e.perturbation[1]):.1f} deg). The reference is the SLAM-corrected pose, "
        "not survey ground truth: these are disagreements with that solution.",
        "",
        "The localiser's checks:",
        "",
        *(f"- {check}" for check in e.checks),
        "",
        f"Outcomes: {reasons}.",
        "",
        "| | median | p90 | max |",
        "|---|---|---|---|",
    ]
    for name, unit in (("position_mm", "mm"), ("heading_deg", "deg")):
        for label in ("ok", "ok_not_degenerate", "degenerate", "recovered", "all"):
            key = f"{name}_{label}"
            if f"{key}_median" in s:
                scans = label.replace("_", " ")
                lines.append(
                    f"| {name.split('_')[0]} ({unit}), {scans} scans | {s[key + '_median']:.2f} "
                    f"| {s[key + '_p90']:.2f} | {s[key + '_max']:.2f} |"
                )
    beams = e.beams
    lines += [
        "",
        f"Lost: {s['lost_icp']:.1%} by ICP ({s['degenerate_tracked']:.0f} degenerate scans "
        f"tracked with the prior kept along the weak direction; the old rule, degenerate = lost: "
        f"{s['lost_old_rule']:.1%}); {s['lost_after_relocalisation']:.1%} still lost after "
        "relocalisation around the guess.",
    ]
    lines += ["", f"Median time per scan ({beams} beams): {s['median_ms']:.2f} ms.", ""]
    files.append(_write(out / "radish-evaluation.md", "\n".join(lines)))
    return files


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    fig.clf()
    import matplotlib.pyplot as plt

    plt.close(fig)
    return path


def _write(path: Path, text: str) -> Path:
    path.write_text(text, encoding="utf-8")
    return path
