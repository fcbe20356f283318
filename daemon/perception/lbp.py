"""Local binary patterns (LBP), radius 1, 8 circular neighbours, vectorised.

The codes equal ``skimage.feature.local_binary_pattern(gray, P=8, R=1, method=...)`` exactly on
integer images, for every method offered here, at a fraction of its run time.

How the exactness is kept
-------------------------
scikit-image samples neighbour ``i`` at ``(r - sin(2 pi i / 8), c + cos(2 pi i / 8))`` rounded to 5
decimals, reads the four diagonal samples by bilinear interpolation with zero outside the image,
and sets bit ``i`` when ``sample - centre >= 0``. The four axis samples are plain neighbours, so
their bits are integer comparisons. A diagonal sample's difference to the centre is a fixed 3x3
correlation of the image (the weights 0.70711 / 0.29289 are known in advance), computed in one
``cv2.filter2D`` pass. On uint8 images the difference is scaled by 128, offset by 128 and rounded
to uint8 (saturated): a difference that is not an exact tie is at least ``0.70711e-5 * 71 ~=
5e-4`` away from zero (71 is the smallest non-zero ``|70711 a + 29289 b|`` for ``|a| <= 255,
|b| <= 510``), so a value other than 128 has the true sign (the float error is far below 0.5).
Pixels at 128 are unsure: exact ties (the far corner equal to the centre and the two side
corners ``E + b``, ``E - b``: flat areas, ramps, smooth cloth), where scikit-image's result
depends on float rounding, and rare near-ties. Where a diagonal has few of them (a photograph:
1-2 %), they are listed and recomputed with scikit-image's float64 formula, operation for
operation, on those pixels only. Where it has many (> 2 %: the synthetic frames' JPEG cloth), an
exact tie's result is known in advance: it depends only on the pixel's row and column weights
(the offsets ``i + 0.70711`` round differently in each binade) and on the sign of ``b``, and for
all but a few rows and columns it is "always set", "set iff b >= 0" or "set iff b <= 0" (found
once by running the formula on every possible tie, :func:`_tie_rule`), so whole rectangles are
decided with full-image comparisons; near-ties and the mixed rows and columns take the formula.
Wider integer types use a float64 pass and recompute within ``_TIE_TOLERANCE`` of zero.
Float images take that exact formula everywhere (slower, same codes).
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
_TIE_TOLERANCE = 2.5e-4
_UINT8_SCALE = 128.0
#: above this share of unsure pixels a diagonal's exact ties are decided by their rule with
#: full-image comparisons (a fixed cost); below it they are listed and recomputed one by one
_RULED_TIES_SHARE = 0.02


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
_KERNELS_UINT8 = {b: k * _UINT8_SCALE for b, k in _KERNELS.items()}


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


def _set_bit(codes: np.ndarray, flags: np.ndarray, bit: int) -> None:
    """OR ``1 << bit`` into ``codes`` where ``flags`` (bool, or uint8 0/255) is set."""
    if flags.dtype == np.bool_:
        flags = flags.view(np.uint8) * np.uint8(255)
    # in place on the (fresh) flags; numpy, as cv2's scalar + mask forms are ~100x slower
    np.bitwise_and(flags, np.uint8(1 << bit), out=flags)
    np.bitwise_or(codes, flags, out=codes)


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
    # stride, stride + 1 (views: no index arrays). uint8 times float64 is exact.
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


@lru_cache(maxsize=64)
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
    centre = np.arange(256, dtype=np.float64)[:, None]
    b = np.arange(-255, 256, dtype=np.float64)[None, :]
    valid = (np.abs(b) <= centre) & (np.abs(b) <= 255 - centre)

    def corner(dr: int, dc: int) -> np.ndarray:
        if dr != 0 and dc == 0:
            return centre + b
        if dr == 0 and dc != 0:
            return centre - b
        return centre + 0 * b        # the centre itself or the far corner (equal to it)

    top = near_c * corner(first_r, first_c) + far_c * corner(first_r, first_c + 1)
    bottom = near_c * corner(first_r + 1, first_c) + far_c * corner(first_r + 1, first_c + 1)
    sample = near_r * top + far_r * bottom
    sample -= centre
    got = (sample >= 0)[valid]
    b_all = np.broadcast_to(b, valid.shape)[valid]
    for rule, expected in ((_TIE_ONES, np.ones_like(got)), (_TIE_SIDE_GE, b_all >= 0),
                           (_TIE_SIDE_LE, b_all <= 0)):
        if np.array_equal(got, expected):
            return rule
    return _TIE_MIXED


def _runs(labels: np.ndarray) -> list[tuple[int, int, int]]:
    """Maximal runs ``(start, stop, label)`` of equal values in a 1-D array."""
    cuts = np.flatnonzero(np.diff(labels)) + 1
    starts = np.concatenate([[0], cuts])
    stops = np.concatenate([cuts, [len(labels)]])
    return [(int(a), int(z), int(labels[a])) for a, z in zip(starts, stops)]


@lru_cache(maxsize=16)
def _tie_layout(h: int, w: int, bit: int) -> tuple[tuple[slice, slice, int], ...]:
    """Rectangles ``(rows, cols, rule)`` covering an ``h x w`` image, each with one tie rule of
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


def _diagonal_ties(flags: np.ndarray, gray: np.ndarray, padded: np.ndarray, unsure: np.ndarray,
                   bit: int, codes: np.ndarray, scratch: tuple[np.ndarray, ...]) -> None:
    """Decide diagonal ``bit`` at its unsure pixels (``unsure``: uint8 0/255 where the scaled
    difference rounded to 0). Exact ties take their rule (:func:`_tie_rule`) with full-image
    comparisons, ORed into ``flags`` (uint8 0/255, the bit's sure decisions, not yet in
    ``codes``); the rest (near-ties, and ties where the rule is mixed) take scikit-image's formula
    on those pixels, set in ``codes`` directly. ``scratch``: three uint8 arrays of the image's
    shape (reused: fresh ones cost page faults)."""
    h, w = gray.shape
    first_r, first_c = int(np.floor(_ROW_OFFSETS[bit])), int(np.floor(_COL_OFFSETS[bit]))
    dr = first_r if first_r != 0 else first_r + 1      # the corner rows / columns that are not
    dc = first_c if first_c != 0 else first_c + 1      # the centre's
    far = padded[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
    side = padded[1 + dr:1 + dr + h, 1:1 + w]          # the corner in the centre's column
    # an unsure pixel whose far corner equals the centre is an exact tie (|diff| < 1/256 with
    # the far corner equal leaves the sides' sum zero); the others are near-ties
    tie, near, decided_buffer = scratch
    value = np.uint8(1 << bit)
    cv2.compare(far, gray, cv2.CMP_EQ, dst=tie)
    cv2.bitwise_and(tie, unsure, dst=tie)
    cv2.subtract(unsure, tie, dst=near)                 # unsure and not an exact tie
    exact_pixels = []
    for rows, cols, rule in _tie_layout(h, w, bit):
        if rule == _TIE_MIXED:                          # a few rows / columns: every unsure one
            local = np.flatnonzero(unsure[rows, cols])
            if len(local):
                width = cols.stop - cols.start
                r, c = local // width + rows.start, local % width + cols.start
                exact_pixels.append(r * w + c)
            near[rows, cols] = 0
            continue
        if rule == _TIE_ONES:
            decided = tie[rows, cols]
        else:
            decided = decided_buffer[rows, cols]
            cv2.compare(side[rows, cols], gray[rows, cols],
                        cv2.CMP_GE if rule == _TIE_SIDE_GE else cv2.CMP_LE, dst=decided)
            cv2.bitwise_and(decided, tie[rows, cols], dst=decided)
        view = flags[rows, cols]
        np.bitwise_or(view, decided & value, out=view)
    if cv2.countNonZero(near):                          # rare: a full scan only then
        points = cv2.findNonZero(near)                  # (N, 1, 2) x, y
        exact_pixels.append(points[:, 0, 1].astype(np.intp) * w + points[:, 0, 0])
    if exact_pixels:
        _fix_unsure(codes, np.unique(np.concatenate(exact_pixels)), padded, bit)


_SCRATCH = threading.local()


def _uint8_scratch(h: int, w: int) -> dict[str, np.ndarray]:
    """This thread's work arrays for an ``h x w`` uint8 image (kept for the last shape: fresh
    full-size arrays cost page faults, a good part of the run time on a 1280x960 frame)."""
    cached = getattr(_SCRATCH, "arrays", None)
    if cached is None or cached["flags"].shape != (h, w):
        u8 = {name: np.empty((h, w), dtype=np.uint8)
              for name in ("flags", "unsure", "tie", "near", "decided")}
        cached = dict(u8, padded=np.empty((h + 2, w + 2), dtype=np.uint8),
                      unsure_bool=np.empty((h, w), dtype=np.bool_),
                      scaled=np.empty((h, w), dtype=np.uint8))
        _SCRATCH.arrays = cached
    return cached


def _default_codes(gray: np.ndarray) -> np.ndarray:
    h, w = gray.shape
    fast_uint8 = gray.dtype == np.uint8
    work = _uint8_scratch(h, w) if fast_uint8 else None

    # axis neighbours: exact comparisons on a zero-padded copy
    if fast_uint8:
        padded = cv2.copyMakeBorder(gray, 1, 1, 1, 1, cv2.BORDER_CONSTANT, dst=work["padded"], value=0)
    else:
        padded = np.pad(gray, 1, mode="constant", constant_values=0)
    codes = None
    # one flags buffer for every bit
    flags = work["flags"] if fast_uint8 else np.empty((h, w), dtype=np.uint8)
    for bit, (dr, dc) in _AXES.items():
        neighbour = padded[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
        if fast_uint8:
            cv2.compare(neighbour, gray, cv2.CMP_GE, dst=flags)
        else:
            np.greater_equal(neighbour, gray, out=flags.view(np.bool_))
            flags *= np.uint8(255)
        if codes is None:           # bit 0: the codes start as its 0/1 flags
            codes = np.bitwise_and(flags, np.uint8(1 << bit))
        else:
            _set_bit(codes, flags, bit)

    if np.issubdtype(gray.dtype, np.floating):
        every_pixel = np.arange(h * w)
        for bit in _DIAGONALS:
            _fix_unsure(codes, every_pixel, padded, bit)
        return codes

    image64 = None if fast_uint8 else np.ascontiguousarray(gray, dtype=np.float64)
    if fast_uint8:
        unsure, unsure_bool, scaled = work["unsure"], work["unsure_bool"], work["scaled"]
        scratch = (work["tie"], work["near"], work["decided"])
    else:
        unsure = np.empty((h, w), dtype=np.bool_)
        scaled = np.empty((h, w), dtype=np.float64)
    for bit in _DIAGONALS:
        if fast_uint8:
            # differences scaled by 128 and rounded to int16 (|diff| <= 255 fits); a non-zero
            # result has the true sign (float error << 0.5), a zero is a tie or a near-tie
            # (as uint8 offset by 128, saturated: the sign and the zero survive, and the
            # passes over the image that follow are uint8; OpenCV rounds float sums either way)
            cv2.filter2D(gray, cv2.CV_8U, _KERNELS_UINT8[bit], dst=scaled, delta=128.0,
                         borderType=cv2.BORDER_CONSTANT)
            cv2.compare(scaled, 128, cv2.CMP_GT, dst=flags)
            np.bitwise_and(flags, np.uint8(1 << bit), out=flags)   # 1 << bit where > 0
            # the unsure pixels (a few % of a photo: flat areas and ramps; on smooth cloth
            # mostly exact ties of two neighbours symmetric about the centre)
            cv2.compare(scaled, 128, cv2.CMP_EQ, dst=unsure)
            if cv2.countNonZero(unsure) > _RULED_TIES_SHARE * h * w:
                _diagonal_ties(flags, gray, padded, unsure, bit, codes, scratch)
            else:   # few: listing them and running the formula there is cheaper
                np.equal(scaled, 128, out=unsure_bool)
                _fix_unsure(codes, np.flatnonzero(unsure_bool), padded, bit)
            np.bitwise_or(codes, flags, out=codes)
        else:
            cv2.filter2D(image64, cv2.CV_64F, _KERNELS[bit], dst=scaled, borderType=cv2.BORDER_CONSTANT)
            cv2.compare(scaled, _TIE_TOLERANCE, cv2.CMP_GT, dst=flags)
            _set_bit(codes, flags, bit)
            np.less_equal(np.abs(scaled), _TIE_TOLERANCE, out=unsure)
            _fix_unsure(codes, np.flatnonzero(unsure), padded, bit)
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
