"""The chessboard target: its inner-corner grid and the corners' coordinates on the board."""

from __future__ import annotations

import re
from dataclasses import dataclass

import numpy as np

_SIZE = re.compile(r"^\s*(\d+)\s*[xX×]\s*(\d+)\s*$")


@dataclass(frozen=True)
class Chessboard:
    """A planar chessboard with `cols` x `rows` inner corners and square side `square_m`.

    Board frame: origin at the first inner corner, x along a row (cols), y down the
    columns (rows), z = x cross y into the board (away from a camera looking at it).
    """

    cols: int = 9
    rows: int = 6
    square_m: float = 0.025

    def __post_init__(self) -> None:
        if self.cols < 3 or self.rows < 3:
            raise ValueError(f"a chessboard needs at least 3x3 inner corners, got {self.cols}x{self.rows}")
        if not np.isfinite(self.square_m) or self.square_m <= 0:
            raise ValueError(f"square size must be a positive length in metres, got {self.square_m}")

    @classmethod
    def parse(cls, size: str, square_m: float) -> Chessboard:
        """From a size such as '9x6' (inner corners, columns x rows) and the square side in metres."""
        match = _SIZE.match(size)
        if match is None:
            raise ValueError(f"board size {size!r} must look like COLSxROWS (inner corners), e.g. 9x6")
        return cls(int(match.group(1)), int(match.group(2)), float(square_m))

    @property
    def pattern_size(self) -> tuple[int, int]:
        """OpenCV's patternSize (points per row, points per column)."""
        return (self.cols, self.rows)

    @property
    def n_corners(self) -> int:
        return self.cols * self.rows

    @property
    def colour_disambiguates(self) -> bool:
        """True when a 180-degree turn of the board changes its colouring, so the
        square colours fix the corner order (inner-square grid (cols-1)x(rows-1) with
        cols + rows odd)."""
        return (self.cols + self.rows) % 2 == 1

    def p_corners_in_board_m(self) -> np.ndarray:
        """(N, 3) float32 corner positions in the board frame, row-major (x fastest), z = 0."""
        grid = np.mgrid[0 : self.cols, 0 : self.rows].T.reshape(-1, 2)
        pts = np.zeros((self.n_corners, 3), np.float32)
        pts[:, :2] = grid * self.square_m
        return pts
