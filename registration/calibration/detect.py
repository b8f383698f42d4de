"""Chessboard corner detection with a canonical corner order.

OpenCV's detectors may return the corners of the same board starting from
either end (and, in principle, mirrored); stereo calibration needs corner i of
the left view to be corner i of the right view. `canonical_order` fixes the
order from the board itself: the grid's handedness in the image, then the
colour of the first inner square (dark), which a 180-degree turn changes on a
board with cols + rows odd (9x6). On boards where colour cannot tell, the first
corner is the one nearest the image's top-left.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from registration.calibration.board import Chessboard
from registration.calibration.config import DetectionConfig


@dataclass
class BoardDetection:
    """The board's inner corners found in one image."""

    path: Path
    corners_px: np.ndarray  # (N, 1, 2) float32, canonical order (row-major as Chessboard's points)
    method: str  # "sb" or "classic"
    image_size: tuple[int, int]  # (width, height)


class DetectionError(Exception):
    """An image was skipped: unreadable, or no complete board found. The message names the file."""

    def __init__(self, path: Path | str, reason: str):
        self.path = Path(path)
        self.reason = reason
        super().__init__(f"{self.path}: {reason}")


def read_calibration_image(path: Path | str) -> np.ndarray:
    """The image as 8-bit gray; DetectionError if it is missing, unreadable or empty."""
    path = Path(path)
    if not path.is_file():
        raise DetectionError(path, "image file not found")
    img = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
    if img is None or img.size == 0:
        raise DetectionError(path, "image unreadable or corrupt")
    return img


def _signed_area_px2(grid: np.ndarray) -> float:
    """Signed area of the outer corner quad (positive: board x right, y down in the image)."""
    quad = np.array([grid[0, 0], grid[0, -1], grid[-1, -1], grid[-1, 0]], dtype=np.float64)
    x, y = quad[:, 0], quad[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _square_intensity(image: np.ndarray, grid: np.ndarray, i: int, j: int) -> float:
    """Mean intensity inside the inner square whose top-left corner is grid[j, i]."""
    quad = np.array([grid[j, i], grid[j, i + 1], grid[j + 1, i + 1], grid[j + 1, i]], dtype=np.float64)
    centre = quad.mean(axis=0)
    samples = np.vstack([centre + 0.4 * (quad - centre), centre + 0.2 * (quad - centre), centre[None]])
    map_x = samples[:, 0:1].astype(np.float32)
    map_y = samples[:, 1:2].astype(np.float32)
    return float(np.mean(cv2.remap(image, map_x, map_y, cv2.INTER_LINEAR)))


def canonical_order(corners_px: np.ndarray, image: np.ndarray, board: Chessboard) -> np.ndarray:
    """The corners (N, 1, 2) reordered so that the order depends on the board, not the detector."""
    grid = corners_px.reshape(board.rows, board.cols, 2)
    if _signed_area_px2(grid) < 0:  # mirrored labelling: reverse each row
        grid = grid[:, ::-1]
    if board.colour_disambiguates:
        first = _square_intensity(image, grid, 0, 0)
        neighbour = _square_intensity(image, grid, 1, 0)
        if first > neighbour:  # first inner square must be the dark one
            grid = grid[::-1, ::-1]
    elif grid[0, 0].sum() > grid[-1, -1].sum():
        grid = grid[::-1, ::-1]
    return np.ascontiguousarray(grid.reshape(-1, 1, 2), dtype=np.float32)


def _detect_sb(image: np.ndarray, board: Chessboard, cfg: DetectionConfig) -> np.ndarray | None:
    flags = cv2.CALIB_CB_NORMALIZE_IMAGE
    if cfg.sb_exhaustive:
        flags |= cv2.CALIB_CB_EXHAUSTIVE
    if cfg.sb_accuracy:
        flags |= cv2.CALIB_CB_ACCURACY
    found, corners = cv2.findChessboardCornersSB(image, board.pattern_size, flags=flags)
    return corners if found and corners is not None and len(corners) == board.n_corners else None


def _subpix_window(corners: np.ndarray, board: Chessboard, window_px: int) -> int:
    """The cornerSubPix half-window, kept under half the smallest corner spacing."""
    grid = corners.reshape(board.rows, board.cols, 2)
    spacing = min(
        float(np.min(np.linalg.norm(np.diff(grid, axis=1), axis=2))),
        float(np.min(np.linalg.norm(np.diff(grid, axis=0), axis=2))),
    )
    return int(max(2, min(window_px, spacing // 2 - 1)))


def _detect_classic(image: np.ndarray, board: Chessboard, cfg: DetectionConfig) -> np.ndarray | None:
    """The classic detector as OpenCV's stereo_calib sample runs it (enlarging the image when it fails)."""
    flags = cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE
    for scale in range(1, max(1, cfg.classic_max_scale) + 1):
        scaled = (
            image
            if scale == 1
            else cv2.resize(image, None, fx=scale, fy=scale, interpolation=cv2.INTER_LINEAR_EXACT)
        )
        found, corners = cv2.findChessboardCorners(scaled, board.pattern_size, flags=flags)
        if found and corners is not None and len(corners) == board.n_corners:
            corners = (corners / scale).astype(np.float32)
            win = _subpix_window(corners, board, cfg.subpix_window_px)
            criteria = (
                cv2.TERM_CRITERIA_COUNT + cv2.TERM_CRITERIA_EPS,
                cfg.subpix_max_iter,
                cfg.subpix_eps_px,
            )
            return cv2.cornerSubPix(image, corners, (win, win), (-1, -1), criteria)
    return None


def detect_board(
    image: np.ndarray, board: Chessboard, cfg: DetectionConfig | None = None, path: Path | str = "<image>"
) -> BoardDetection:
    """Find all inner corners of `board` in `image`; DetectionError when the board is not complete."""
    cfg = cfg or DetectionConfig()
    corners, method = None, ""
    if cfg.method in ("auto", "sb"):
        corners, method = _detect_sb(image, board, cfg), "sb"
    if corners is None and cfg.method in ("auto", "classic"):
        corners, method = _detect_classic(image, board, cfg), "classic"
    if corners is None:
        raise DetectionError(path, f"no complete {board.cols}x{board.rows} chessboard found")
    ordered = canonical_order(corners, image, board)
    return BoardDetection(Path(path), ordered, method, (image.shape[1], image.shape[0]))


def detect_board_in_file(
    path: Path | str, board: Chessboard, cfg: DetectionConfig | None = None
) -> BoardDetection:
    """Read and detect; DetectionError naming the file when it cannot be used."""
    return detect_board(read_calibration_image(path), board, cfg, path)
