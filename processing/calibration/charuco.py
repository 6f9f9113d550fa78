"""ChArUco detection in raw calibration frames (OpenCV's ``cv2.aruco.CharucoDetector``)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import numpy.typing as npt

from processing.calibration.frame_index import BoardDefinition

F64 = npt.NDArray[np.float64]
I32 = npt.NDArray[np.int32]


@dataclass(frozen=True, eq=False)
class CharucoView:
    """The chessboard corners found in one frame.

    Attributes
    ----------
    pose_index : int
        Which board pose (shared by every camera that saw it).
    ids : (N,) int32
        ChArUco corner ids.
    object_mm : (N, 3) float64
        Corner positions in the board frame (origin top-left corner, x along
        the squares, y down them, z = 0), mm.
    image_px : (N, 2) float64
        Detected corners (u, v) = (column, row), pixel centres at integers.
    """

    pose_index: int
    ids: I32
    object_mm: F64
    image_px: F64


def opencv_board(board: BoardDefinition) -> cv2.aruco.CharucoBoard:
    """The board as ``cv2.aruco.CharucoBoard``."""
    dictionary = getattr(cv2.aruco, board.dictionary, None)
    if not isinstance(dictionary, int):
        raise ValueError(f"unknown ArUco dictionary {board.dictionary!r}")
    dic = cv2.aruco.getPredefinedDictionary(dictionary)
    return cv2.aruco.CharucoBoard(
        (board.squares_x, board.squares_y), board.square_mm, board.marker_mm, dic
    )


def to_8bit(image_dn: npt.NDArray[np.uint16], *, black_level_dn: float) -> npt.NDArray[np.uint8]:
    """Black-subtracted frame scaled so its 99.5th percentile is 255 (for the detector only)."""
    signal = image_dn.astype(np.float32) - np.float32(black_level_dn)
    top = float(np.percentile(signal, 99.5))
    scale = 255.0 / top if top > 0 else 1.0
    return np.clip(signal * scale, 0.0, 255.0).astype(np.uint8)


def detect_charuco(
    image_dn: npt.NDArray[np.uint16],
    board: BoardDefinition,
    *,
    pose_index: int,
    black_level_dn: float,
    min_corners: int = 8,
) -> CharucoView | None:
    """Detect the board's chessboard corners in a raw (H, W) frame; None if too few.

    Parameters
    ----------
    image_dn : (H, W) uint16
        Raw DN including the black level.
    board : BoardDefinition
        The board from the archive's calibration index.
    pose_index : int
        The board pose this frame shows.
    black_level_dn : float
        Sensor black level, DN.
    min_corners : int
        Fewer corners than this (a board seen too obliquely) gives None.
    """
    cv_board = opencv_board(board)
    detector = cv2.aruco.CharucoDetector(cv_board)
    corners, ids, _, _ = detector.detectBoard(to_8bit(image_dn, black_level_dn=black_level_dn))
    if ids is None or len(ids) < min_corners:
        return None
    obj, img = cv_board.matchImagePoints(corners, ids)  # type: ignore[call-overload]
    image_px = refine_corners(
        image_dn, np.asarray(img, dtype=np.float64).reshape(-1, 2), black_level_dn=black_level_dn
    )
    return CharucoView(
        pose_index=pose_index,
        ids=np.asarray(ids, dtype=np.int32).reshape(-1),
        object_mm=np.asarray(obj, dtype=np.float64).reshape(-1, 3),
        image_px=image_px,
    )


def refine_corners(
    image_dn: npt.NDArray[np.uint16], corners_px: F64, *, black_level_dn: float
) -> F64:
    """Chessboard corners re-fitted on the full-precision frame (``cv2.cornerSubPix``).

    The detector refines on the 8-bit copy with its own window; on SIMULATED
    1/8 frames that leaves 0.12 px RMS against the true corners, this 0.05 px.
    The half-window is a tenth of the square's size in pixels (the marker's
    edges start an eighth of a square from the corner and must stay outside).

    Parameters
    ----------
    image_dn : (H, W) uint16, raw DN including the black level
    corners_px : (N, 2) float64, (u, v) of the detected corners
    black_level_dn : sensor black level, DN

    Returns
    -------
    (N, 2) float64, refined (u, v), px
    """
    if len(corners_px) < 2:
        return corners_px.copy()
    d = np.linalg.norm(corners_px[:, None, :] - corners_px[None, :, :], axis=2)
    np.fill_diagonal(d, np.inf)
    square_px = float(np.median(d.min(axis=1)))
    half = int(np.clip(round(square_px / 10.0), 2, 12))
    signal = image_dn.astype(np.float32) - np.float32(black_level_dn)
    top = float(np.percentile(signal, 99.5))
    signal /= np.float32(top if top > 0 else 1.0)
    pts = corners_px.astype(np.float32).reshape(-1, 1, 2).copy()
    criteria = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 100, 1e-4)
    out = cv2.cornerSubPix(signal, pts, (half, half), (-1, -1), criteria)
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def common_corners(a: CharucoView, b: CharucoView) -> tuple[F64, F64, F64]:
    """Corners seen in both views of one pose: (object (N, 3), image in a (N, 2), in b (N, 2))."""
    shared, ia, ib = np.intersect1d(a.ids, b.ids, return_indices=True)
    del shared
    return a.object_mm[ia], a.image_px[ia], b.image_px[ib]
