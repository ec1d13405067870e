"""The crane's shapes (crane_sc.viz.scene.Shape) drawn with matplotlib, headless: the README's pictures and
``crane-sc scene BAG`` draw what crane_markers published, read back from a bag (crane_sc.nodes.crane_markers
.from_markers), so the picture is the one RViz or Foxglove shows, in the x-z plane of the view frame."""
from __future__ import annotations

from ..analysis.plots import pyplot

__all__ = ["draw", "scene_figure"]

_LEGEND = {"load": "load (estimate)", "load_true": "load (simulator's truth)", "load_desired": "desired load",
           "planned_path": "planned path", "trolley": "trolley", "end_stops": "end stops"}


def draw(ax, shapes) -> None:
    """Draw ``shapes`` on the matplotlib axes ``ax`` (x along the rail, z up, equal scale, m)."""
    seen = set()
    for sh in shapes:
        label = _LEGEND.get(sh.name) if sh.name not in seen else None
        seen.add(sh.name)
        xs, zs = [p[0] for p in sh.points], [p[1] for p in sh.points]
        # marker sizes are in m; matplotlib's in points: drawn as circles / squares in data units instead
        if sh.kind == "line":
            ax.plot(xs, zs, color=sh.color[:3], alpha=sh.color[3], lw=max(0.8, 30.0 * sh.size), label=label,
                    solid_capstyle="round")
        elif sh.kind in ("sphere", "cube"):
            from matplotlib.patches import Circle, Rectangle
            (x, z), r = sh.points[0], 0.5 * sh.size
            patch = Circle((x, z), r) if sh.kind == "sphere" else Rectangle((x - r, z - r), 2 * r, 2 * r)
            patch.set(facecolor=sh.color[:3], alpha=sh.color[3], edgecolor="none", label=label, zorder=3)
            ax.add_patch(patch)
        elif sh.kind == "text":
            ax.text(xs[0], zs[0], sh.text, color=sh.color[:3], ha="center", va="bottom", fontsize=8)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("x along the rail [m]")
    ax.set_ylabel("z up [m]")
    ax.grid(True, lw=0.3)


def scene_figure(frames, path: str, title: str = "") -> str:
    """One panel per (time s, shapes) of ``frames``, side by side; writes the PNG ``path`` and returns it."""
    plt = pyplot()
    fig, axes = plt.subplots(1, len(frames), figsize=(4.2 * len(frames) + 1.0, 4.2), squeeze=False)
    for ax, (t, shapes) in zip(axes[0], frames):
        draw(ax, shapes)
        ax.set_title(f"t = {t:.1f} s", fontsize=10)
    handles, labels = axes[0][0].get_legend_handles_labels()
    for ax in axes[0][1:]:
        for h, lab in zip(*ax.get_legend_handles_labels()):
            if lab not in labels:
                handles.append(h)
                labels.append(lab)
    fig.legend(handles, labels, loc="lower center", ncol=min(6, len(labels)), fontsize=8, frameon=False)
    if title:
        fig.suptitle(title, fontsize=11)
    fig.tight_layout(rect=(0, 0.08, 1, 0.95 if title else 1))
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
