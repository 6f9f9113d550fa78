"""A PNG of the tile layout: the frame, the painting, each tile and the serpentine path."""

from __future__ import annotations

from pathlib import Path

from edge.plan.scan_plan import ScanPlan


def draw_layout(plan: ScanPlan, path: Path) -> Path:
    """Draw ``plan``'s tiles over the painting and the gantry frame into ``path`` (PNG).

    x to the right, y downwards (row 0 at the top), as seen from the rig.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Rectangle

    cfg = plan.config
    g = plan.grid
    p = cfg.painting
    aspect = (p.height_mm + 2 * g.tile_height_mm) / (p.width_mm + 2 * g.tile_width_mm)
    fig, ax = plt.subplots(figsize=(8, max(3.0, 8 * aspect)))
    ax.add_patch(
        Rectangle((0, 0), cfg.rig.frame_width_mm, cfg.rig.frame_height_mm, fill=False, ls=":")
    )
    ax.add_patch(
        Rectangle(
            (p.origin_x_mm, p.origin_y_mm), p.width_mm, p.height_mm, color="#d9c48c", alpha=0.6
        )
    )
    for t in g.tiles:
        x0, y0 = t.x_mm - g.tile_width_mm / 2, t.y_mm - g.tile_height_mm / 2
        ax.add_patch(
            Rectangle((x0, y0), g.tile_width_mm, g.tile_height_mm, fill=False, lw=0.8, ec="#1f4e79")
        )
        ax.text(t.x_mm, t.y_mm, f"{t.index + 1}\n{t.tile_id}", ha="center", va="center", size=6)
    xs = [t.x_mm for t in g.tiles]
    ys = [t.y_mm for t in g.tiles]
    ax.plot(xs, ys, "-", color="#c0392b", lw=0.8, alpha=0.7)
    # Zoom on the painting with a tile of margin; the dotted frame shows where it hangs.
    mx, my = g.tile_width_mm, g.tile_height_mm
    ax.set_xlim(
        max(-10, p.origin_x_mm - mx),
        min(cfg.rig.frame_width_mm + 10, p.origin_x_mm + p.width_mm + mx),
    )
    ax.set_ylim(
        min(cfg.rig.frame_height_mm + 10, p.origin_y_mm + p.height_mm + my),
        max(-10, p.origin_y_mm - my),
    )  # y down, as the gantry sees it
    ax.set_aspect("equal")
    ax.set_xlabel("x (mm)")
    ax.set_ylabel("y (mm)")
    overlap = 1 - g.step_x_mm / g.tile_width_mm if g.cols > 1 else 0.0
    ax.set_title(
        f"{p.name}: {g.cols} x {g.rows} tiles, overlap {overlap:.0%} (x), "
        f"est. {plan.estimate.describe()}",
        size=8,
    )
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120, bbox_inches="tight")
    plt.close(fig)
    return path
