"""Plausible paint relief: canvas weave, a ground layer and overlapping impasto strokes.

Every shape is drawn in millimetres from the seed, then sampled at the pixel
centres, so the same seed gives the same painting at any pixel size.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

from processing.synthetic.fields import F64, Grid, box_averaged_cos_gain, smooth_field

I32 = npt.NDArray[np.int32]


@dataclass(frozen=True)
class WeaveParams:
    """Plain-weave canvas as it shows through the ground.

    ``thread_pitch_mm`` is the spacing of neighbouring threads; the over/under
    pattern repeats every two threads, so the height has period
    ``2 * thread_pitch_mm`` along x and y. ``amplitude_um`` is peak to peak.
    """

    thread_pitch_mm: float = 0.5
    amplitude_um: float = 35.0
    wobble_mm: float = 0.05


@dataclass(frozen=True)
class StrokeParams:
    """A family of brush strokes; lengths in mm, thicknesses in µm."""

    per_cm2: float = 0.25
    length_mm: tuple[float, float] = (8.0, 30.0)
    width_mm: tuple[float, float] = (2.0, 6.0)
    thickness_um: tuple[float, float] = (80.0, 350.0)
    bend_per_mm: float = 0.03
    bristle_ridges: tuple[int, int] = (3, 9)
    ridge_depth: float = 0.35
    end_pile: float = 0.6
    edge_softness: float = 0.6


@dataclass(frozen=True)
class FlowerParams:
    """Sunflower-like clusters: a thick dabbed centre with radial petal strokes."""

    per_100cm2: float = 0.6
    radius_mm: tuple[float, float] = (18.0, 40.0)
    petals: tuple[int, int] = (14, 26)
    petal_thickness_um: tuple[float, float] = (250.0, 600.0)
    centre_dabs: int = 40
    centre_thickness_um: tuple[float, float] = (300.0, 700.0)


@dataclass(frozen=True)
class ReliefParams:
    """Everything that shapes a relief. ``max_height_um`` bounds the tallest point."""

    weave: WeaveParams = field(default_factory=WeaveParams)
    ground_um: float = 60.0
    ground_variation_um: float = 10.0
    strokes: StrokeParams = field(default_factory=StrokeParams)
    flowers: FlowerParams | None = None
    max_height_um: float = 1100.0
    orientation_scale_mm: float = 60.0

    @classmethod
    def sunflowers(cls) -> ReliefParams:
        """Dense impasto up to 1.1 mm with flower heads, like the paper's Sunflowers."""
        return cls(
            # Tuned so ~11-14 % of the surface tilts > 10 deg (paper: 13.3 % normal mask).
            strokes=StrokeParams(
                per_cm2=2.0,
                width_mm=(3.0, 8.0),
                thickness_um=(60.0, 300.0),
                ridge_depth=0.25,
                edge_softness=0.9,
            ),
            flowers=FlowerParams(),
            max_height_um=1100.0,
        )

    @classmethod
    def moderate(cls) -> ReliefParams:
        """Thinner, sparser strokes (a smoothly painted picture)."""
        return cls(
            strokes=StrokeParams(per_cm2=0.3, thickness_um=(40.0, 200.0)),
            max_height_um=600.0,
        )


@dataclass(frozen=True)
class Relief:
    """A generated relief and its parts, all (H, W) on the painting grid.

    ``height_um`` = ``ground_um`` + ``weave_um`` (as it shows through the paint)
    + ``paint_um``; ``stroke_id`` is the topmost stroke at each pixel (0: none),
    for the gloss generator to give some strokes their own gloss.
    """

    height_um: F64
    ground_um: F64
    weave_um: F64
    paint_um: F64
    stroke_id: I32
    n_strokes: int


@dataclass(frozen=True)
class _Stroke:
    cx: float
    cy: float
    angle: float
    length: float
    width: float
    thickness: float
    bend: float
    ridges: int
    ridge_phase: float
    ridge_depth: float
    end_pile: float
    softness: float


def canvas_weave(grid: Grid, params: WeaveParams, *, rng: np.random.Generator) -> F64:
    """Plain-weave height (H, W) in µm, zero mean, ``amplitude_um`` peak to peak.

    ``cos(pi x / s) cos(pi y / s)`` puts alternating bumps where warp passes
    over weft; slow random wobble keeps the threads from being ruler-straight.
    Each cosine is averaged over the pixel footprint (see ``box_averaged_cos_gain``).
    """
    s = params.thread_pitch_mm
    gain = box_averaged_cos_gain(2.0 * s, grid.pixel_mm)
    if gain == 0.0 or params.amplitude_um == 0.0:
        return np.zeros((grid.rows, grid.cols))
    wx = params.wobble_mm * smooth_field(grid, scale_mm=20.0, rng=rng)
    wy = params.wobble_mm * smooth_field(grid, scale_mm=20.0, rng=rng)
    x = grid.x_mm()[None, :] + wx
    y = grid.y_mm()[:, None] + wy
    return 0.5 * params.amplitude_um * gain * gain * np.cos(np.pi * x / s) * np.cos(np.pi * y / s)


def _draw_stroke_params(
    rng: np.random.Generator, p: StrokeParams, cx: float, cy: float, angle: float
) -> _Stroke:
    return _Stroke(
        cx=cx,
        cy=cy,
        angle=angle,
        length=float(rng.uniform(*p.length_mm)),
        width=float(rng.uniform(*p.width_mm)),
        thickness=float(rng.uniform(*p.thickness_um)),
        bend=float(rng.normal(0.0, p.bend_per_mm)),
        ridges=int(rng.integers(p.bristle_ridges[0], p.bristle_ridges[1] + 1)),
        ridge_phase=float(rng.uniform(0, 2 * np.pi)),
        ridge_depth=p.ridge_depth * float(rng.uniform(0.5, 1.0)),
        end_pile=p.end_pile * float(rng.uniform(0.3, 1.0)),
        softness=p.edge_softness,
    )


def _plan_strokes(grid: Grid, params: ReliefParams, rng: np.random.Generator) -> list[_Stroke]:
    """All strokes in painting order (background first, flowers on top)."""
    w_mm, h_mm = grid.width_mm, grid.height_mm
    orient_grid = Grid.for_size(w_mm, h_mm, max(1.0, params.orientation_scale_mm / 8.0))
    orient = smooth_field(orient_grid, scale_mm=params.orientation_scale_mm, rng=rng)
    base_angle = float(rng.uniform(0, np.pi))
    strokes: list[_Stroke] = []
    n_bg = round(params.strokes.per_cm2 * w_mm * h_mm / 100.0)
    for _ in range(n_bg):
        cx = float(rng.uniform(-5.0, w_mm + 5.0))
        cy = float(rng.uniform(-5.0, h_mm + 5.0))
        i = min(orient_grid.rows - 1, max(0, int(cy / orient_grid.pixel_mm)))
        j = min(orient_grid.cols - 1, max(0, int(cx / orient_grid.pixel_mm)))
        angle = base_angle + 0.9 * float(orient[i, j]) + float(rng.normal(0.0, 0.25))
        strokes.append(_draw_stroke_params(rng, params.strokes, cx, cy, angle))
    fp = params.flowers
    if fp is None:
        return strokes
    n_fl = round(fp.per_100cm2 * w_mm * h_mm / 10000.0)
    for _ in range(n_fl):
        fx = float(rng.uniform(0.1 * w_mm, 0.9 * w_mm))
        fy = float(rng.uniform(0.1 * h_mm, 0.9 * h_mm))
        radius = float(rng.uniform(*fp.radius_mm))
        n_pet = int(rng.integers(fp.petals[0], fp.petals[1] + 1))
        petal = StrokeParams(
            length_mm=(0.5 * radius, 0.75 * radius),
            width_mm=(0.15 * radius, 0.3 * radius),
            thickness_um=fp.petal_thickness_um,
            bend_per_mm=0.02,
            bristle_ridges=(4, 10),
            ridge_depth=0.45,
            end_pile=0.8,
        )
        for k in range(n_pet):
            a = 2 * np.pi * k / n_pet + float(rng.normal(0, 0.08))
            r = 0.62 * radius
            strokes.append(
                _draw_stroke_params(rng, petal, fx + r * np.cos(a), fy + r * np.sin(a), float(a))
            )
        dab = StrokeParams(
            length_mm=(0.12 * radius, 0.3 * radius),
            width_mm=(0.06 * radius, 0.14 * radius),
            thickness_um=fp.centre_thickness_um,
            bend_per_mm=0.05,
            bristle_ridges=(2, 5),
            ridge_depth=0.3,
            end_pile=0.9,
        )
        for _ in range(fp.centre_dabs):
            rr = 0.35 * radius * np.sqrt(float(rng.uniform()))
            aa = float(rng.uniform(0, 2 * np.pi))
            strokes.append(
                _draw_stroke_params(
                    rng,
                    dab,
                    fx + rr * np.cos(aa),
                    fy + rr * np.sin(aa),
                    float(rng.uniform(0, np.pi)),
                )
            )
    return strokes


@dataclass(frozen=True)
class _StrokeFootprint:
    """One stroke's paint: pixels ``rows``/``cols`` of the grid and the thickness there (µm)."""

    rows: npt.NDArray[np.intp]
    cols: npt.NDArray[np.intp]
    thickness_um: F64


def _render_stroke(grid: Grid, s: _Stroke) -> _StrokeFootprint | None:
    """Paint thickness of one stroke, or None if it misses the grid."""
    half_u = 0.5 * s.length
    half_v = 0.5 * s.width + abs(s.bend) * half_u**2
    ca, sa = abs(np.cos(s.angle)), abs(np.sin(s.angle))
    reach_x = ca * half_u + sa * half_v + 0.1
    reach_y = sa * half_u + ca * half_v + 0.1
    p = grid.pixel_mm
    c0 = max(0, int(np.floor((s.cx - reach_x) / p)))
    c1 = min(grid.cols, int(np.ceil((s.cx + reach_x) / p)) + 1)
    r0 = max(0, int(np.floor((s.cy - reach_y) / p)))
    r1 = min(grid.rows, int(np.ceil((s.cy + reach_y) / p)) + 1)
    if c1 <= c0 or r1 <= r0:
        return None
    x = ((np.arange(c0, c1) + 0.5) * p - s.cx).astype(np.float32)
    y = ((np.arange(r0, r1) + 0.5) * p - s.cy).astype(np.float32)
    ca32, sa32 = np.float32(np.cos(s.angle)), np.float32(np.sin(s.angle))
    u = x[None, :] * ca32 + y[:, None] * sa32
    v = y[:, None] * ca32 - x[None, :] * sa32
    v -= np.float32(s.bend) * u * u  # parabolic bend of the brush path
    # Cheap test on the whole window, exact profile only on the pixels it keeps.
    near = (np.abs(u) < np.float32(half_u)) & (np.abs(v) < np.float32(0.5 * s.width))
    rr, cc = np.nonzero(near)
    if rr.size == 0:
        return None
    uu = u[rr, cc].astype(np.float64)
    vv = v[rr, cc].astype(np.float64)
    t = uu / s.length + 0.5  # 0 at the start of the stroke, 1 at its end
    half = 0.5 * s.width * np.sqrt(np.sin(np.pi * t)) + 1e-9  # rounded ends
    d = vv / half
    keep = np.abs(d) < 1.0
    if not keep.any():
        return None
    d, t = d[keep], t[keep]
    cross = (1.0 - d * d) ** s.softness
    ridges = 1.0 - s.ridge_depth * 0.5 * (
        1.0 + np.cos(np.pi * s.ridges * (d + 1.0) + s.ridge_phase)
    )
    along = 0.55 + 0.45 * t + s.end_pile * np.exp(-(((t - 0.88) / 0.07) ** 2))
    return _StrokeFootprint(
        rows=rr[keep] + r0, cols=cc[keep] + c0, thickness_um=s.thickness * cross * ridges * along
    )


def generate_relief(
    width_mm: float, height_mm: float, *, pixel_mm: float, params: ReliefParams, seed: int
) -> Relief:
    """Paint relief over a canvas weave and ground.

    Parameters
    ----------
    width_mm, height_mm : float
        Painting size in millimetres.
    pixel_mm : float
        Sampling pitch (0.025 at full resolution).
    params : ReliefParams
        Shape of the weave, ground and strokes; ``max_height_um`` bounds the result.
    seed : int
        The same seed gives the same painting at any ``pixel_mm``.

    Returns
    -------
    Relief
        Maps of shape (H, W) = (round(height_mm / pixel_mm), round(width_mm / pixel_mm)).

    Notes
    -----
    A new stroke lies on the wet paint below and pushes part of it aside (half
    of the underlying paint under the stroke's core is displaced). The stack of
    strokes is then soft-limited pointwise with ``L * tanh(paint / L)`` so the
    tallest point stays below ``max_height_um`` at every pixel size.
    """
    grid = Grid.for_size(width_mm, height_mm, pixel_mm)
    rng_weave, rng_ground, rng_strokes = (np.random.default_rng([seed, k]) for k in range(3))
    weave = canvas_weave(grid, params.weave, rng=rng_weave)
    ground = (
        params.ground_um
        + params.ground_variation_um
        * np.clip(smooth_field(grid, scale_mm=30.0, rng=rng_ground), -2.5, 2.5)
        / 2.5
    )
    paint = np.zeros((grid.rows, grid.cols))
    stroke_id = np.zeros((grid.rows, grid.cols), dtype=np.int32)
    flat_paint, flat_id = paint.reshape(-1), stroke_id.reshape(-1)  # views
    strokes = _plan_strokes(grid, params, rng_strokes)
    for k, s in enumerate(strokes, start=1):
        fp = _render_stroke(grid, s)
        if fp is None:
            continue
        core = np.clip(fp.thickness_um / max(s.thickness, 1e-9), 0.0, 1.0)
        flat = fp.rows * grid.cols + fp.cols
        below = flat_paint[flat]
        flat_paint[flat] = below * (1.0 - 0.5 * core) + fp.thickness_um
        flat_id[flat] = k
    # Weave shows through thin paint only.
    weave_seen = weave * np.exp(-paint / 40.0)
    headroom = params.max_height_um - (params.ground_um + params.ground_variation_um)
    headroom -= 0.5 * params.weave.amplitude_um
    if headroom <= 0.0:
        raise ValueError("max_height_um leaves no room for paint above ground and weave")
    paint = headroom * np.tanh(paint / headroom)
    height = np.maximum(ground + weave_seen + paint, 0.0)
    return Relief(
        height_um=height,
        ground_um=ground,
        weave_um=weave_seen,
        paint_um=paint,
        stroke_id=stroke_id,
        n_strokes=len(strokes),
    )


def flat_relief(
    width_mm: float, height_mm: float, *, pixel_mm: float, ground_um: float = 0.0
) -> Relief:
    """A perfectly flat surface at ``ground_um`` (for gloss-correction tests)."""
    grid = Grid.for_size(width_mm, height_mm, pixel_mm)
    zeros = np.zeros((grid.rows, grid.cols))
    return Relief(
        height_um=zeros + ground_um,
        ground_um=zeros + ground_um,
        weave_um=zeros.copy(),
        paint_um=zeros.copy(),
        stroke_id=np.zeros((grid.rows, grid.cols), dtype=np.int32),
        n_strokes=0,
    )


def slope_fraction(height_um: F64, *, pixel_mm: float, threshold_deg: float) -> float:
    """Fraction of pixels whose surface normal is more than ``threshold_deg`` from +z.

    This is the paper's normal-mask criterion applied to the true relief.
    """
    gy, gx = np.gradient(height_um / 1000.0, pixel_mm)
    tilt = np.degrees(np.arctan(np.hypot(gx, gy)))
    return float(np.mean(tilt > threshold_deg))


def cast_shadow_mask(
    height_um: F64, *, pixel_mm: float, incidence_deg: float, from_plus_x: bool = True
) -> npt.NDArray[np.bool_]:
    """Pixels in the cast shadow of the relief for a distant light in the x-z plane.

    The light comes from +x (or -x) at ``incidence_deg`` from the painting's normal
    (the gloss module's LED panel sits at Brewster's angle, 56.3 deg, on +x). A
    pixel is shadowed when some relief towards the light rises above the ray:
    ``h(x') > h(x) + (x' - x) cot(incidence)`` for some ``x' > x``.

    Returns
    -------
    (H, W) bool
    """
    h = np.asarray(height_um, dtype=np.float64) / 1000.0
    if not from_plus_x:
        return cast_shadow_mask(height_um[:, ::-1], pixel_mm=pixel_mm, incidence_deg=incidence_deg)[
            :, ::-1
        ]
    rise = 1.0 / np.tan(np.radians(incidence_deg))  # ray height gained per mm towards the light
    x = np.arange(h.shape[1]) * pixel_mm
    g = h - rise * x  # shadowed iff some x' > x has g(x') > g(x)
    rev = np.maximum.accumulate(g[:, ::-1], axis=1)[:, ::-1]
    ahead = np.full_like(g, -np.inf)
    ahead[:, :-1] = rev[:, 1:]
    return np.asarray(ahead > g + 1e-9)
