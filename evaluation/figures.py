"""Figures of a comparison: power per controller and speed, cumulative energy, knee
angle / torque traces, body-height oscillation. PNGs with axes, units and legends."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from sim.metrics import cumulative_energy, steady_window


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _save(fig, axes, path: Path, legend_ax=None) -> Path:
    """Grid, legend, tight layout, PNG, close: the common tail of every figure."""
    plt = _plt()
    for a in axes:
        a.grid(alpha=0.3)
    (legend_ax or axes[0]).legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def power_bars(groups: list[dict], path: Path) -> Path:
    """Mean power ± std per controller (bars) at each commanded speed (groups)."""
    plt = _plt()
    controllers = sorted({g["controller"] for g in groups})
    speeds = sorted({g["speed_cmd_mps"] for g in groups})
    width = 0.8 / max(len(controllers), 1)
    fig, ax = plt.subplots(figsize=(7, 4))
    for k, ctrl in enumerate(controllers):
        xs, ms, ss = [], [], []
        for j, v in enumerate(speeds):
            g = next((g for g in groups if g["controller"] == ctrl and g["speed_cmd_mps"] == v), None)
            if g is not None and math.isfinite(g["power_mean_w_mean"]):
                xs.append(j + (k - (len(controllers) - 1) / 2) * width)
                ms.append(g["power_mean_w_mean"])
                ss.append(g["power_mean_w_std"])
        ax.bar(xs, ms, width, yerr=ss, capsize=3, label=ctrl)
    ax.set_xticks(range(len(speeds)), [f"{v:.2f}" for v in speeds])
    ax.set_xlabel("commanded speed [m/s]")
    ax.set_ylabel("mean motor power Σ|τ q̇| [W]")
    ax.set_title("Motor power (mean ± std over runs that did not fall)")
    ax.grid(axis="y", alpha=0.3)
    ax.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def trace_figures(traces: dict[tuple[str, float], Path], warmup_s: float, out: Path) -> list[Path]:
    """From one saved record per (controller, speed): cumulative energy, knee traces, height."""
    plt = _plt()
    paths = []
    data = {}
    for key, path in sorted(traces.items()):
        with np.load(path) as f:
            data[key] = {k: f[k] for k in ("t", "qpos", "tau", "qd_leg", "leg_qpos_index")}
    if not data:
        return paths

    fig, ax = plt.subplots(figsize=(7, 4))
    for (ctrl, v), d in data.items():
        win = steady_window(d["t"], warmup_s)
        if win.any():
            ax.plot(d["t"][win] - warmup_s, cumulative_energy(d["tau"][win], d["qd_leg"][win], 0.001), label=f"{ctrl} {v:.2f} m/s")
    ax.set_xlabel("time after warm-up [s]")
    ax.set_ylabel("cumulative motor energy [J]")
    ax.set_title("Cumulative energy (run 0 of each controller and speed)")
    paths.append(_save(fig, [ax], out / "cumulative_energy.png"))

    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 5.5), sharex=True)
    for (ctrl, v), d in data.items():
        win = (d["t"] >= warmup_s) & (d["t"] < warmup_s + 3.0)
        knee = d["qpos"][:, d["leg_qpos_index"][8]]  # knee_pitch_l
        a1.plot(d["t"][win], knee[win], lw=1, label=f"{ctrl} {v:.2f} m/s")
        a2.plot(d["t"][win], d["tau"][win, 8], lw=1)
    a1.set_ylabel("left knee angle [rad]")
    a2.set_ylabel("left knee torque [Nm]")
    a2.set_xlabel("time [s]")
    a1.set_title("Left knee over 3 s after the warm-up")
    paths.append(_save(fig, [a1, a2], out / "knee_traces.png"))

    fig, ax = plt.subplots(figsize=(8, 3.5))
    for (ctrl, v), d in data.items():
        win = (d["t"] >= warmup_s) & (d["t"] < warmup_s + 3.0)
        ax.plot(d["t"][win], d["qpos"][win, 2], lw=1, label=f"{ctrl} {v:.2f} m/s")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("base height [m]")
    ax.set_title("Body-height oscillation over 3 s after the warm-up")
    paths.append(_save(fig, [ax], out / "body_height.png"))
    return paths
