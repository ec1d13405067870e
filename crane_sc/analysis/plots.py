"""Standard figures of a crane run (matplotlib, Agg backend): load path, swing, inputs, tracking error."""
from __future__ import annotations

import numpy as np

__all__ = ["plot_runs", "plot_swing_damping", "pyplot"]


def pyplot():
    """matplotlib.pyplot on the Agg backend (files only, no display needed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_runs(runs: dict, path: str, title: str) -> str:
    """Compare runs (label -> LoopResult-like with t, z_d, z, y, y_hat, u) in four panels; writes ``path``."""
    plt = pyplot()
    fig, ax = plt.subplots(2, 2, figsize=(11, 7.5))
    first = next(iter(runs.values()))
    ax[0, 0].plot(first.z_d[:, 0], first.z_d[:, 1], "k--", lw=1.5, label="desired $z_d$")
    for label, r in runs.items():
        line, = ax[0, 0].plot(r.z[:, 0], r.z[:, 1], lw=1, label=label)
        c = line.get_color()
        ax[0, 1].plot(r.t, np.degrees(r.y[:, 2]), color=c, lw=1, label=f"{label} true")
        ax[0, 1].plot(r.t, np.degrees(r.y_hat[:, 2]), color=c, lw=0.8, ls=":", label=f"{label} estimated")
        ax[1, 0].plot(r.t, r.u[:, 0], color=c, lw=1, label=f"{label} $u_s$")
        ax[1, 0].plot(r.t, r.u[:, 1], color=c, lw=1, ls="--", label=f"{label} $u_\\ell$")
        ax[1, 1].semilogy(r.t, 1e3 * np.hypot(*(r.z - r.z_d).T) + 1e-6, color=c, lw=1, label=label)
    ax[0, 0].set(xlabel="$x_2$ in m", ylabel="$z_2$ in m (down)", title="load path")
    ax[0, 0].invert_yaxis()
    ax[0, 0].set_aspect("equal", adjustable="datalim")
    ax[0, 1].set(xlabel="t in s", ylabel="$\\varphi$ in deg", title="swing angle (dotted: UKF estimate)")
    ax[1, 0].set(xlabel="t in s", ylabel="command in m/s", title="inputs")
    ax[1, 1].set(xlabel="t in s", ylabel="|z - $z_d$| in mm", title="load tracking error")
    for a in ax.flat:
        a.grid(True, alpha=0.3)
        a.legend(fontsize=7)
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_swing_damping(runs: dict, path: str, title: str, t_on: float) -> str:
    """Fig. 4 style: swing angle and trolley command of several runs; feedback switched on at ``t_on``."""
    plt = pyplot()
    fig, ax = plt.subplots(2, 1, figsize=(9, 6), sharex=True)
    for label, r in runs.items():
        line, = ax[0].plot(r.t, np.degrees(r.y[:, 2]), lw=1, label=f"{label}")
        ax[0].plot(r.t, np.degrees(r.y_hat[:, 2]), lw=0.7, ls=":", color=line.get_color())
        ax[1].plot(r.t, r.u[:, 0], lw=1, label=f"{label}", color=line.get_color())
    for a in ax:
        a.axvline(t_on, color="k", lw=0.8, ls="--")
        a.grid(True, alpha=0.3)
        a.legend(fontsize=8)
    ax[0].set(ylabel="$\\varphi$ in deg (dotted: UKF)", title=title)
    ax[1].set(xlabel="t in s", ylabel="$u_s$ in m/s")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
