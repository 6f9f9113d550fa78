"""The true specular peak of a SIMULATED painting: what the rig's gloss measurement means.

``PaintingTruth.specular`` is the GGX weight ρ_s of the renderer's microfacet
lobe. What the gloss module (and a glossmeter, and the paper's ρ_s, "varying
in relative intensity due to micro-scale roughness scattering") measures is
the specular *peak*: the share of that lobe reflected into the aperture of
the instrument, which also falls with the roughness α. On this rig the
aperture is the LED panel: a flat patch of material (ρ_s, α) at the tile
centre, seen by the gloss camera at Brewster's angle, reflects

    ρ_s · P_panel(α) · G₁(θ_B, α)²

of the panel's luminance (Fresnel and illuminance normalised out), with the
renderer's own slope-space integral ``P_panel`` and Smith masking ``G₁``
(``shading.fill_gloss``). This module evaluates that map, for evaluation only.
"""

from __future__ import annotations

import numpy as np
import numpy.typing as npt

from processing.virtual_rig.optics import ggx_slope_probability_in_polygon, smith_g1_ggx
from processing.virtual_rig.rig import Rig

F64 = npt.NDArray[np.float64]
FloatArray = npt.NDArray[np.floating]

#: Samples of the α table (log-spaced over the renderer's clip range 1e-3..1).
_TABLE_SIZE = 400


def flat_patch_lobe_share(
    rig: Rig, roughness: F64, *, stage_xy_mm: tuple[float, float] = (0.0, 0.0)
) -> F64:
    """``P_panel(α) · G₁(θ_v, α)²`` of a flat patch at the tile centre, per α.

    Parameters
    ----------
    rig : the rig whose gloss camera and LED panel define the geometry
        (stage (0, 0) poses, as stored in ``Rig``)
    roughness : (...) GGX α, in (0, 1]
    stage_xy_mm : gantry position; the patch is at world (x, y, 0), normal +z

    Returns
    -------
    (...) float64 in [0, 1]: the share of the lobe of unit ρ_s that reaches the camera
    """
    s = np.array([stage_xy_mm[0], stage_xy_mm[1], 0.0])
    p = s
    cam_centre = rig.cam_gloss.centre + s
    view = (cam_centre - p) / np.linalg.norm(cam_centre - p)
    to_c = rig.led_panel.corners() + s - p
    l_c = to_c / np.linalg.norm(to_c, axis=-1, keepdims=True)
    h_c = l_c + view
    h_c /= np.linalg.norm(h_c, axis=-1, keepdims=True)
    # Normal +z: the tangent axes are world x and y (as in fill_gloss with n = z).
    slopes = h_c[:, :2] / h_c[:, 2:3]  # (4, 2)
    a = np.asarray(roughness, np.float64)
    verts = np.broadcast_to(slopes, (*a.shape, 4, 2))
    prob = ggx_slope_probability_in_polygon(verts, a)
    return np.asarray(prob * smith_g1_ggx(np.asarray(view[2]), a) ** 2, np.float64)


def specular_peak(
    specular: FloatArray,
    roughness: FloatArray,
    rig: Rig,
    *,
    stage_xy_mm: tuple[float, float] = (0.0, 0.0),
) -> npt.NDArray[np.float32]:
    """True specular peak ``ρ_s · P_panel(α) · G₁²`` at the rig's reference geometry.

    The lobe share depends on α alone (fixed geometry), so it is tabulated on
    a log-spaced α grid and interpolated (relative error < 1e-4).

    Parameters
    ----------
    specular : (H, W) GGX weight ρ_s in [0, 1] (``PaintingTruth.specular`` or a
        resampled copy)
    roughness : (H, W) GGX α in (0, 1], same shape (sampled like ``specular``)
    rig : defines the reference geometry (tile centre, gloss camera, LED panel)
    stage_xy_mm : gantry position of the reference tile

    Returns
    -------
    (H, W) float32, same scale as ρ_s (a mirror-smooth patch gives ρ_s)
    """
    if np.shape(specular) != np.shape(roughness):
        raise ValueError(
            f"specular {np.shape(specular)} and roughness {np.shape(roughness)} differ in shape"
        )
    table_a = np.geomspace(1e-3, 1.0, _TABLE_SIZE)
    table_p = flat_patch_lobe_share(rig, table_a, stage_xy_mm=stage_xy_mm)
    a = np.clip(np.asarray(roughness, np.float64), 1e-3, 1.0)
    share = np.interp(np.log(a), np.log(table_a), table_p)
    return np.asarray(np.asarray(specular, np.float64) * share, np.float32)
