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
``cv2.filter2D`` pass. On uint8 images the difference is scaled by 128 and rounded to int16: a
difference that is not an exact tie is at least ``0.70711e-5 * 71 ~= 5e-4`` away from zero (71 is
the smallest non-zero ``|70711 a + 29289 b|`` for ``|a| <= 255, |b| <= 510``), so a non-zero
rounded value has the true sign (the float error is far below 0.5). Pixels that round to zero
(exact ties of flat areas and ramps, where scikit-image's result depends on float rounding, and
the rare near-ties; a few per cent of a photograph) are listed per diagonal and recomputed with
scikit-image's float64 formula, operation for operation, on those pixels only.
Wider integer types use a float64 pass and recompute within ``_TIE_TOLERANCE`` of zero.
Float images take that exact formula everywhere (slower, same codes).
"""

from __future__ import annotations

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


def _default_codes(gray: np.ndarray) -> np.ndarray:
    h, w = gray.shape
    codes = np.zeros((h, w), dtype=np.uint8)
    fast_uint8 = gray.dtype == np.uint8

    # axis neighbours: exact comparisons on a zero-padded copy
    if fast_uint8:
        padded = cv2.copyMakeBorder(gray, 1, 1, 1, 1, cv2.BORDER_CONSTANT, value=0)
    else:
        padded = np.pad(gray, 1, mode="constant", constant_values=0)
    for bit, (dr, dc) in _AXES.items():
        neighbour = padded[1 + dr:1 + dr + h, 1 + dc:1 + dc + w]
        _set_bit(codes, cv2.compare(neighbour, gray, cv2.CMP_GE) if fast_uint8
                 else neighbour >= gray, bit)

    if np.issubdtype(gray.dtype, np.floating):
        every_pixel = np.arange(h * w)
        for bit in _DIAGONALS:
            _fix_unsure(codes, every_pixel, padded, bit)
        return codes

    image64 = None if fast_uint8 else np.ascontiguousarray(gray, dtype=np.float64)
    for bit in _DIAGONALS:
        if fast_uint8:
            # differences scaled by 128 and rounded to int16 (|diff| <= 255 fits); a non-zero
            # result has the true sign (float error << 0.5), a zero is a tie or a near-tie
            scaled = cv2.filter2D(gray, cv2.CV_16S, _KERNELS[bit] * _UINT8_SCALE,
                                  borderType=cv2.BORDER_CONSTANT)
            bits = cv2.compare(scaled, 0, cv2.CMP_GT)
            unsure = scaled == 0
        else:
            diff = cv2.filter2D(image64, cv2.CV_64F, _KERNELS[bit], borderType=cv2.BORDER_CONSTANT)
            bits = cv2.compare(diff, _TIE_TOLERANCE, cv2.CMP_GT)
            unsure = np.abs(diff) <= _TIE_TOLERANCE
        _set_bit(codes, bits, bit)
        # the unsure pixels (a few % of a photo: flat areas and ramps), recomputed exactly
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
