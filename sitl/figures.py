"""PNG figures of the paper's Figs. 8-13 from closed-loop logs (dicts of numpy arrays)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

AXES = ("x", "y", "z")
NEVER_EXCEED_GAMMA_DEG = 20.0


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def position_tracking(logs: dict[str, dict], path: Path):
    """Fig. 8: r^R, r_r (and the augmented reference for PCA), balloon r^Q, per configuration."""
    plt = _plt()
    fig, ax = plt.subplots(3, len(logs), figsize=(5 * len(logs), 8), sharex=True, squeeze=False)
    for j, (name, log) in enumerate(logs.items()):
        t = log["t"]
        for i in range(3):
            a = ax[i, j]
            a.plot(t, log["r_ref_nominal"][:, i], "k--", lw=1, label="r_r nominal")
            a.plot(t, log["r_ref"][:, i], "r", lw=1, label="r_r tracked")
            a.plot(t, log["r"][:, i], "b", lw=1, label="r^R")
            a.plot(t, log["r_balloon"][:, i], "g", lw=1, label="r^Q")
            a.set_ylabel(f"{AXES[i]} [m]")
            a.grid(alpha=0.3)
        ax[0, j].set_title(name)
        ax[-1, j].set_xlabel("t [s]")
    ax[0, 0].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def position_error(logs: dict[str, dict], path: Path):
    """Fig. 9: e_p = r_r - r^R (tilde e_p for PCA)."""
    plt = _plt()
    fig, ax = plt.subplots(3, len(logs), figsize=(5 * len(logs), 7), sharex=True, squeeze=False)
    for j, (name, log) in enumerate(logs.items()):
        for i in range(3):
            ax[i, j].plot(log["t"], log["e_p"][:, i], lw=1)
            ax[i, j].set_ylabel(f"e_{AXES[i]} [m]")
            ax[i, j].grid(alpha=0.3)
        ax[0, j].set_title(name)
        ax[-1, j].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def thrust_tracking(name: str, log: dict, path: Path):
    """Figs. 10-12: thrust vector t, its reference t_r, the command t_c (and tilde t_c)."""
    plt = _plt()
    fig, ax = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    t = log["t"]
    for i in range(3):
        ax[i].plot(t, log["t_cmd"][:, i], "k--", lw=0.8, label="t_c")
        if not np.array_equal(log["t_cmd_aug"], log["t_cmd"]):
            ax[i].plot(t, log["t_cmd_aug"][:, i], "m", lw=0.8, label="tilde t_c")
        ax[i].plot(t, log["t_ref"][:, i], "r", lw=1, label="t_r")
        ax[i].plot(t, log["t_vec"][:, i], "b", lw=1, label="t")
        ax[i].set_ylabel(f"t_{AXES[i]} [N]")
        ax[i].grid(alpha=0.3)
    ax[0].set_title(f"thrust vector tracking, {name}")
    ax[0].legend(fontsize=7)
    ax[-1].set_xlabel("t [s]")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def rope_angle(logs: dict[str, dict], path: Path):
    """Fig. 13: gamma of eq. (15) for every configuration, with the never-exceed 20 deg."""
    plt = _plt()
    fig, ax = plt.subplots(figsize=(9, 4))
    for name, log in logs.items():
        ax.plot(log["t"], np.degrees(log["gamma"]), lw=1, label=name)
    ax.axhline(NEVER_EXCEED_GAMMA_DEG, color="k", ls=":", label="never exceed 20 deg")
    ax.set_ylabel("gamma [deg]")
    ax.set_xlabel("t [s]")
    ax.set_ylim(0, 95)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
