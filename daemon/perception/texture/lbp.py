"""Local binary patterns (LBP), radius 1, 8 circular neighbours, vectorised.

The codes equal ``skimage.feature.local_binary_pattern(gray, P=8, R=1, method=...)`` exactly on
integer images, for every method offered here, at a fraction of its run time.

How the exactness is kept
-------------------------
scikit-image samples neighbour ``i`` at ``(r - sin(2 pi i / 8), c + cos(2 pi i / 8))`` rounded to 5
decimals, reads the four diagonal samples by bilinear interpolation with zero outside the image,
and sets bit ``i`` when ``sample - centre >= 0``. The four axis samples are plain neighbours, so
their bits are integer comparisons.

A diagonal sample's corners are the centre ``c``, the far corner ``F`` and two side corners
``S1`` (in the centre's column) and ``S2`` (in its row); with the weights 0.70711 / 0.29289 the
exact difference is ``0.70711e-5 * X``, ``X = 70711 (F - c) + 29289 (S1 + S2 - 2c)``. On uint8
images ``|F - c| <= 255`` and ``|S1 + S2 - 2c| <= 510``, and in that box ``X`` has the sign of
``Y = 577 (F - c) + 239 (S1 + S2 - 2c)`` (577 / 239 lies between the two best approximations of
70711 / 29289 the box holds, 408 / 169 and 169 / 70; checked on every point by a test), and both
are zero only when ``F == c`` and ``S1 + S2 == 2c``. Where ``X != 0``, ``|X| >= 71``: the sample
differs from the centre by at least 5e-4, far above scikit-image's float64 rounding (~1e-13), so
its bit is ``Y > 0``. ``Y`` is an integer 3x3 correlation: one ``cv2.filter2D`` pass whose float32
sums of integers below 2**24 are exact, written as ``128 + Y`` saturated to uint8.

Where ``Y == 0`` (an exact tie: flat areas, ramps, smooth cloth after JPEG) scikit-image's result
depends on float rounding. It depends only on the pixel's row and column weights (the offsets
``r + 0.70711`` round differently in each binade) and the sign of ``S1 - c``, and for all but a
few rows and columns it is "always set", "set iff S1 >= c" or "set iff S2 >= c" (found once by
running the formula on every possible tie, :func:`_tie_rule`). Both side conditions are axis bits
already computed, so each rectangle of one rule ORs 1 or that axis bit plane (values < 128) into
``128 + Y``: a tie becomes 129 exactly where it is set, and every other value keeps its side of
128. One threshold at 128 then gives the bit. The ties in the few mixed rows and columns take
scikit-image's float64 formula, operation for operation, on those pixels only.

Integer images of other dtypes whose values lie in 0..255 take the uint8 path (same values, same
float64 arithmetic in scikit-image). Wider values use a float64 pass and recompute the pixels
within a tolerance of zero with the formula; float images take the formula everywhere (slower,
same codes).
"""

from __future__ import annotations

import threading
from functools import lru_cache

import cv2
import numpy as np

#: supported methods and the number of histogram bins of each
N_BINS = {"default": 256, "ror": 256, "uniform": 10, "nri_uniform": 59}
METHODS = tuple(N_BINS)

_P = 8
_ANGLES = 2 * np.pi * np.arange(_P, dtype=np.float64) / _P
#: scikit-image's sample offsets (rows, cols) for P=8, R=1, rounded to 5 decimals as it does
_ROW_OFFSETS = np.round(-np.sin(_ANGLES), 5)
_COL_OFFSETS = np.round(np.cos(_ANGLES), 5)
_DIAGONALS = (1, 3, 5, 7)
_AXES = {0: (0, 1), 2: (-1, 0), 4: (0, -1), 6: (1, 0)}  # bit -> (row, col) neighbour offset
#: wider integer and float images: differences within this of zero (plus the float64 rounding
#: of the image's magnitude, see _tolerance) are recomputed with scikit-image's formula
_TIE_TOLERANCE = 2.5e-4
#: uint8 images: integer weights of the far and the side corners whose sum has the exact sign of
#: the bilinear difference (see the module docstring), and the offset 128 of the uint8 result
_SIGN_FAR, _SIGN_SIDE = 577, 239
_SIGN_OFFSET = 128


def _rotate_right(value: int, n_bits: int) -> int:
    return (value >> 1) | ((value & 1) << (n_bits - 1))


def _code_table(method: str) -> np.ndarray:
    """Map each 8-bit default code to the code of ``method`` with scikit-image's rules."""
    table = np.zeros(256, dtype=np.uint8)
    for code in range(256):
        bits = [(code >> i) & 1 for i in range(_P)]
        # scikit-image counts transitions along the chain 0..P-1, not around the circle
        changes = sum(bits[i] != bits[i + 1] for i in range(_P - 1))
        if method == "default":
            table[code] = code
        elif method == "ror":
            rotations = [code]
            for _ in range(_P - 1):
                rotations.append(_rotate_right(rotations[-1], _P))
            table[code] = min(rotations)
        elif method == "uniform":
            table[code] = sum(bits) if changes <= 2 else _P + 1
        elif method == "nri_uniform":
            if changes > 2:
                table[code] = _P * (_P - 1) + 2
                continue
            n_ones = sum(bits)
            if n_ones == 0:
                table[code] = 0
            elif n_ones == _P:
                table[code] = _P * (_P - 1) + 1
            else:
                first_one = bits.index(1)
                first_zero = bits.index(0)
                rot_index = n_ones - first_zero if first_one == 0 else _P - first_one
                table[code] = 1 + (n_ones - 1) * _P + rot_index
        else:  # pragma: no cover - guarded by _check_method
            raise AssertionError(method)
    return table


_TABLES = {m: _code_table(m) for m in METHODS}


def _diagonal_kernel(bit: int) -> np.ndarray:
    """3x3 correlation kernel giving (bilinear sample of neighbour ``bit``) - centre."""
    row_sign = int(np.sign(_ROW_OFFSETS[bit]))
    col_sign = int(np.sign(_COL_OFFSETS[bit]))
    far, near = abs(_ROW_OFFSETS[bit]), 1.0 - abs(_ROW_OFFSETS[bit])  # 0.70711, 0.29289
    kernel = np.zeros((3, 3), dtype=np.float64)
    for dr, wr in ((0, near), (row_sign, far)):
        for dc, wc in ((0, near), (col_sign, far)):
            kernel[1 + dr, 1 + dc] += wr * wc
    kernel[1, 1] -= 1.0
    return kernel


_KERNELS = {b: _diagonal_kernel(b) for b in _DIAGONALS}


def _corner_axes(bit: int) -> tuple[int, int]:
    """The axis bits of diagonal ``bit``'s side corners: (the one in the centre's column, the one
    in its row)."""
    row_sign = int(np.sign(_ROW_OFFSETS[bit]))
    col_sign = int(np.sign(_COL_OFFSETS[bit]))
    by_offset = {offset: axis for axis, offset in _AXES.items()}
    return by_offset[(row_sign, 0)], by_offset[(0, col_sign)]


def _sign_kernel(bit: int) -> np.ndarray:
    """3x3 integer correlation kernel giving ``Y = 577 (F - c) + 239 (S1 + S2 - 2c)`` for
    diagonal ``bit`` (F its far corner, S1 / S2 its side corners, c the centre)."""
    row_sign = int(np.sign(_ROW_OFFSETS[bit]))
    col_sign = int(np.sign(_COL_OFFSETS[bit]))
    kernel = np.zeros((3, 3), dtype=np.float64)
    kernel[1 + row_sign, 1 + col_sign] = _SIGN_FAR
    kernel[1 + row_sign, 1] = kernel[1, 1 + col_sign] = _SIGN_SIDE
    kernel[1, 1] = -(_SIGN_FAR + 2 * _SIGN_SIDE)
    return kernel


_SIGN_KERNELS = {b: _sign_kernel(b) for b in _DIAGONALS}
_CORNER_AXES = {b: _corner_axes(b) for b in _DIAGONALS}

def _check_method(method: str) -> None:
    if method not in N_BINS:
        raise ValueError(f"unknown LBP method {method!r}; use one of {', '.join(METHODS)}")


def _check_gray(gray) -> np.ndarray:
    gray = np.asarray(gray)
    if gray.ndim != 2:
        raise ValueError(f"LBP needs a 2-D grey image (H, W), got shape {gray.shape}")
    if gray.size == 0:
        raise ValueError(f"LBP needs a non-empty image, got shape {gray.shape}")
    if not (np.issubdtype(gray.dtype, np.integer) or np.issubdtype(gray.dtype, np.floating)):
        raise ValueError(f"LBP needs an integer or float image, got dtype {gray.dtype}")
    if gray.dtype == np.bool_:
        raise ValueError("LBP needs an integer or float image, got dtype bool")
    return gray


def _axis_weights(n: int, offset: float) -> tuple[np.ndarray, np.ndarray, int]:
    """scikit-image's bilinear weights along one axis for pixels ``0..n-1`` at ``offset``.

    Returns ``(1 - d, d, first)``: (n,) float64 each, computed as scikit-image does
    (``p = i + offset; d = p - floor(p)``), and ``first``, the constant ``floor(p) - i``.
    """
    position = np.arange(n, dtype=np.float64) + offset
    low = np.floor(position)
    d = position - low
    return 1 - d, d, int(np.floor(offset))


def _fix_unsure(codes: np.ndarray, index: np.ndarray, padded: np.ndarray, bit: int) -> None:
    """Set diagonal ``bit`` of ``codes`` with scikit-image's float64 formula (the same operations
    in the same order) at the pixels of flat ``index`` (into ``codes``); that bit must be 0
    there, and elsewhere ``codes`` already has it right."""
    if len(index) == 0:
        return
    h, w = codes.shape
    rows = index // w  # a scalar divisor: faster than divmod
    cols = index - rows * w
    near_r, far_r, first_r = _axis_weights(h, _ROW_OFFSETS[bit])
    near_c, far_c, first_c = _axis_weights(w, _COL_OFFSETS[bit])
    stride = padded.shape[1]
    flat = padded.ravel()
    # the padded image's flat index of each pixel ((r + 1) * stride + c + 1) and of its sample's
    # top-left corner; the other corners are the same takes from the flat image shifted by 1,
    # stride, stride + 1 (views: no index arrays). uint8 times float64 is exact (the other paths
    # pass the float64 image scikit-image reads).
    centre = index + 2 * rows + (stride + 1)
    top_left = centre + (first_r * stride + first_c)
    one_minus_dc, dc = near_c.take(cols), far_c.take(cols)
    top = one_minus_dc * flat.take(top_left) + dc * flat[1:].take(top_left)
    bottom = one_minus_dc * flat[stride:].take(top_left) + dc * flat[stride + 1:].take(top_left)
    sample = near_r.take(rows) * top + far_r.take(rows) * bottom
    sample -= flat.take(centre)
    codes.ravel()[index] |= (sample >= 0).view(np.uint8) << bit


#: how scikit-image's float64 formula decides an exact tie (see :func:`_tie_rule`)
_TIE_ONES, _TIE_SIDE_GE, _TIE_SIDE_LE, _TIE_MIXED = range(4)


def _every_uint8_tie() -> tuple[np.ndarray, np.ndarray]:
    """Every exact tie of a uint8 image: centres ``E`` and side offsets ``b`` with ``E + b`` and
    ``E - b`` in 0..255, as two (N,) float64 arrays."""
    centre, b = np.meshgrid(np.arange(256.0), np.arange(-255.0, 256.0), indexing="ij")
    valid = (np.abs(b) <= centre) & (np.abs(b) <= 255 - centre)
    return centre[valid], b[valid]


_TIE_CENTRES, _TIE_SIDES = _every_uint8_tie()


@lru_cache(maxsize=1024)
def _tie_rule(bit: int, near_r: float, far_r: float, near_c: float, far_c: float) -> int:
    """scikit-image's bit for every exact tie of diagonal ``bit`` at one pair of row and column
    weights, found by running its formula (as :func:`_fix_unsure`) on all of them.

    On uint8 images a diagonal's difference is exactly zero only when the far corner of the
    bilinear sample equals the centre ``E`` and the two side corners are ``E + b`` and ``E - b``
    (``b`` on the corner in the centre's column). The float result then depends on ``E``, ``b``
    and the weights only; for almost every pixel's weights it is one of three rules: always set
    (``_TIE_ONES``), set iff ``b >= 0`` (``_TIE_SIDE_GE``) or iff ``b <= 0`` (``_TIE_SIDE_LE``);
    ``_TIE_MIXED`` otherwise (those pixels take the formula itself)."""
    first_r, first_c = int(np.floor(_ROW_OFFSETS[bit])), int(np.floor(_COL_OFFSETS[bit]))
    centre, b = _TIE_CENTRES, _TIE_SIDES

    def corner(dr: int, dc: int) -> np.ndarray:
        if dr != 0 and dc == 0:
            return centre + b
        if dr == 0 and dc != 0:
            return centre - b
        return centre                # the centre itself or the far corner (equal to it)

    # scikit-image's operations in its order
    top = near_c * corner(first_r, first_c) + far_c * corner(first_r, first_c + 1)
    bottom = near_c * corner(first_r + 1, first_c) + far_c * corner(first_r + 1, first_c + 1)
    sample = near_r * top + far_r * bottom
    sample -= centre
    got = sample >= 0
    for rule, expected in ((_TIE_ONES, True), (_TIE_SIDE_GE, b >= 0), (_TIE_SIDE_LE, b <= 0)):
        if np.array_equal(got, np.broadcast_to(expected, got.shape)):
            return rule
    return _TIE_MIXED


def _runs(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """Maximal runs ``(start, stop, label)`` of equal values in a 1-D array."""
    cuts = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], cuts])
    stops = np.concatenate([cuts, [len(labels)]])
    return [(int(a), int(z), int(labels[a])) for a, z in zip(starts, stops)]


def _canvas_side(n: int) -> int:
    """The power of two (at least 64) that holds ``n`` rows or columns."""
    return max(64, 1 << (n - 1).bit_length())


@lru_cache(maxsize=256)
def _tie_layout(h: int, w: int, bit: int) -> tuple[tuple[slice, slice, int], ...]:
    """Rectangles ``(rows, cols, rule)`` covering an ``h x w`` image, each with one tie rule of
    diagonal ``bit``: the canvas layout of :func:`_canvas_tie_layout` cut to the image (a
    pixel's weights, so its rule, depend on its row and column only, not on the image size)."""
    rects = []
    for rows, cols, rule in _canvas_tie_layout(_canvas_side(h), _canvas_side(w), bit):
        r0, r1 = rows.start, min(rows.stop, h)
        c0, c1 = cols.start, min(cols.stop, w)
        if r0 < r1 and c0 < c1:
            rects.append((slice(r0, r1), slice(c0, c1), rule))
    return tuple(rects)


@lru_cache(maxsize=64)
def _canvas_tie_layout(h: int, w: int, bit: int) -> tuple[tuple[slice, slice, int], ...]:
    """Rectangles ``(rows, cols, rule)`` covering an ``h x w`` canvas, each with one tie rule of
    diagonal ``bit`` (the weights vary with the row and column only through float rounding, so
    there are few)."""
    near_r, far_r, _ = _axis_weights(h, _ROW_OFFSETS[bit])
    near_c, far_c, _ = _axis_weights(w, _COL_OFFSETS[bit])
    row_keys, row_class = np.unique(np.stack([near_r, far_r], 1), axis=0, return_inverse=True)
    col_keys, col_class = np.unique(np.stack([near_c, far_c], 1), axis=0, return_inverse=True)
    rule = np.array([[_tie_rule(bit, *map(float, rk), *map(float, ck)) for ck in col_keys]
                     for rk in row_keys], dtype=np.int64)
    by_pixel_rows = rule[row_class.ravel()]            # (h, n_col_classes)
    rects = []
    for r0, r1, _ in _runs(row_class.ravel()):
        for c0, c1, code in _runs(by_pixel_rows[r0][col_class.ravel()]):
            rects.append((r0, r1, c0, c1, code))
    # merge vertically adjacent rectangles with the same columns and rule
    merged: list[list[int]] = []
    for r0, r1, c0, c1, code in sorted(rects, key=lambda x: (x[2], x[3], x[4], x[0])):
        last = merged[-1] if merged else None
        if last and last[1] == r0 and last[2:] == [c0, c1, code]:
            last[1] = r1
        else:
            merged.append([r0, r1, c0, c1, code])
    return tuple((slice(r0, r1), slice(c0, c1), code) for r0, r1, c0, c1, code in merged)


_SCRATCH = threading.local()


#: work arrays up to this many pixels are kept between calls (~7 bytes a pixel: 14 MB)
_SCRATCH_MAX_PIXELS = 1 << 21


def _uint8_scratch(h: int, w: int) -> dict:
    """This thread's work arrays for an ``h x w`` uint8 image: views of flat buffers kept for
    the largest image so far (up to ``_SCRATCH_MAX_PIXELS``), so that images of other sizes
    in between (crops, patches) do not make them fresh again: fresh full-size arrays cost page
    faults, a good part of the run time on a 1280x960 frame."""
    n_padded = (h + 2) * (w + 2)
    buffers = getattr(_SCRATCH, "buffers", None)
    if buffers is None or len(buffers[0]) < n_padded:
        buffers = [np.empty(n_padded, dtype=np.uint8) for _ in range(2 + len(_AXES))]
        if n_padded <= _SCRATCH_MAX_PIXELS:
            _SCRATCH.buffers = buffers
    padded, signed, *planes = buffers
    return {"padded": padded[:n_padded].reshape(h + 2, w + 2),
            "signed": signed[:h * w].reshape(h, w),
            "axis_planes": {bit: plane[:h * w].reshape(h, w)
                            for bit, plane in zip(_AXES, planes)}}


def _uint8_codes(gray: np.ndarray) -> np.ndarray:
    """Default codes of a (H, W) uint8 image: integer tests only, the ties of the few mixed
    rows and columns excepted (see the module docstring)."""
    gray = np.ascontiguousarray(gray)       # views (crops, transposes) as OpenCV wants them
    h, w = gray.shape
    work = _uint8_scratch(h, w)
    padded = cv2.copyMakeBorder(gray, 1, 1, 1, 1, cv2.BORDER_CONSTANT, dst=work["padded"], value=0)
    planes = work["axis_planes"]            # bit -> 0 or 1 << bit: kept for the diagonals' ties
    for bit, (dr, dc) in _AXES.items():
        plane = planes[bit]
        cv2.compare(padded[1 + dr:1 + dr + h, 1 + dc:1 + dc + w], gray, cv2.CMP_GE, dst=plane)
        np.bitwise_and(plane, np.uint8(1 << bit), out=plane)
    codes = np.bitwise_or(planes[0], planes[2])     # fresh: the caller keeps it
    np.bitwise_or(codes, planes[4], out=codes)
    np.bitwise_or(codes, planes[6], out=codes)

    signed = work["signed"]
    one = np.uint8(1)
    for bit in _DIAGONALS:
        # 128 + Y saturated: > 128 set, < 128 clear, 128 an exact tie
        cv2.filter2D(gray, cv2.CV_8U, _SIGN_KERNELS[bit], dst=signed, delta=float(_SIGN_OFFSET),
                     borderType=cv2.BORDER_CONSTANT)
        column_side, row_side = _CORNER_AXES[bit]
        mixed_ties = []
        for rows, cols, rule in _tie_layout(h, w, bit):
            view = signed[rows, cols]
            if rule == _TIE_ONES:
                np.bitwise_or(view, one, out=view)
            elif rule == _TIE_SIDE_GE:     # set iff S1 >= c: the column side's axis bit
                np.bitwise_or(view, planes[column_side][rows, cols], out=view)
            elif rule == _TIE_SIDE_LE:     # set iff S1 <= c, i.e. S2 >= c at a tie
                np.bitwise_or(view, planes[row_side][rows, cols], out=view)
            else:                          # left at 128 (clear): the formula decides below
                local = np.flatnonzero(view == _SIGN_OFFSET)
                if len(local):
                    width = cols.stop - cols.start
                    mixed_ties.append((local // width + rows.start) * w
                                      + local % width + cols.start)
        cv2.threshold(signed, _SIGN_OFFSET, 1 << bit, cv2.THRESH_BINARY, dst=signed)
        np.bitwise_or(codes, signed, out=codes)
        if mixed_ties:
            _fix_unsure(codes, np.concatenate(mixed_ties), padded, bit)
    return codes


def _tolerance(image: np.ndarray) -> float:
    """How near zero a float64 filter's difference must be to be recomputed: the ties' band plus
    a bound on the rounding of both float64 computations at this image's magnitude."""
    magnitude = float(max(abs(int(image.min())), abs(int(image.max())), 1))
    return _TIE_TOLERANCE + 1e-13 * magnitude


def _default_codes(gray: np.ndarray) -> np.ndarray:
    if np.issubdtype(gray.dtype, np.integer) and gray.dtype != np.uint8:
        if int(gray.min()) >= 0 and int(gray.max()) <= 255:
            # same values, so the same float64 arithmetic in scikit-image: the uint8 path
            gray = gray.astype(np.uint8)
    if gray.dtype == np.uint8:
        return _uint8_codes(gray)

    # wider integers and floats: scikit-image's own arithmetic on the float64 image it reads
    # (integers beyond 2**53 round there, so even the axis tests must be done in float64)
    h, w = gray.shape
    image64 = np.ascontiguousarray(gray, dtype=np.float64)
    padded = np.pad(image64, 1, mode="constant", constant_values=0)
    codes = np.zeros((h, w), dtype=np.uint8)
    for bit, (dr, dc) in _AXES.items():
        neighbour = padded[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
        codes |= (neighbour - image64 >= 0).view(np.uint8) << np.uint8(bit)

    if np.issubdtype(gray.dtype, np.floating):
        every_pixel = np.arange(h * w)
        for bit in _DIAGONALS:
            _fix_unsure(codes, every_pixel, padded, bit)
        return codes

    # a float64 filter decides the pixels far from zero, the formula the rest
    tolerance = _tolerance(gray)
    difference = np.empty((h, w), dtype=np.float64)
    for bit in _DIAGONALS:
        cv2.filter2D(image64, cv2.CV_64F, _KERNELS[bit], dst=difference,
                     borderType=cv2.BORDER_CONSTANT)
        codes |= (difference > tolerance).view(np.uint8) << np.uint8(bit)
        _fix_unsure(codes, np.flatnonzero(np.abs(difference) <= tolerance), padded, bit)
    return codes


def local_binary_pattern(gray, *, method: str = "default") -> np.ndarray:
    """LBP codes with 8 circular neighbours at radius 1 (bilinear sampling, zero outside).

    Parameters
    ----------
    gray : (H, W) integer or float array
        Grey image. Integer images give exactly scikit-image's codes fast; float images take
        the exact (slower) path.
    method : {"default", "ror", "uniform", "nri_uniform"}
        ``default``: 8-bit code (the paper's, rotation-variant, 256 values); ``ror``: minimum
        over bit rotations (rotation-invariant); ``uniform``: number of ones for uniform
        patterns, 9 otherwise (rotation-invariant, 10 values); ``nri_uniform``: the 59
        rotation-variant uniform codes.

    Returns
    -------
    codes : (H, W) uint8
    """
    _check_method(method)
    gray = _check_gray(gray)
    codes = _default_codes(gray)
    if method == "default":
        return codes
    return cv2.LUT(codes, _TABLES[method]).reshape(codes.shape)


def lbp_histogram(codes, *, mask=None, method: str = "default") -> np.ndarray:
    """L1-normalised histogram of LBP codes, optionally inside a mask.

    Parameters
    ----------
    codes : (H, W) integer array from :func:`local_binary_pattern` with the same ``method``
    mask : (H, W) bool, optional
        Pixels to count; all when None. Must select at least one pixel.
    method : str
        Decides the number of bins (``N_BINS[method]``).

    Returns
    -------
    hist : (n_bins,) float64, sums to 1
    """
    _check_method(method)
    codes = np.asarray(codes)
    if codes.ndim != 2 or not np.issubdtype(codes.dtype, np.integer):
        raise ValueError(f"lbp_histogram needs (H, W) integer codes, got shape {codes.shape} "
                         f"dtype {codes.dtype}")
    n_bins = N_BINS[method]
    if mask is None:
        selected = codes.ravel()
    else:
        mask = np.asarray(mask)
        if mask.shape != codes.shape or mask.dtype != np.bool_:
            raise ValueError(f"mask must be bool with the codes' shape {codes.shape}, got "
                             f"{mask.dtype} {mask.shape}")
        selected = codes[mask]
    if selected.size == 0:
        raise ValueError("lbp_histogram needs at least one pixel; the mask selects none")
    if int(selected.max()) >= n_bins:
        raise ValueError(f"code {int(selected.max())} does not fit method {method!r} "
                         f"({n_bins} bins): were the codes made with another method?")
    hist = np.bincount(selected.astype(np.intp, copy=False), minlength=n_bins).astype(np.float64)
    return hist / hist.sum()
