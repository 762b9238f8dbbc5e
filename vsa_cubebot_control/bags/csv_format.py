"""Fast CSV text for numeric columns: numpy digit generation instead of per-value ``repr``.

``repr`` of 13 million floats (600,000 messages x 22 fields) takes tens of seconds in Python;
this module turns whole columns into bytes with a handful of vectorised integer passes. Each
value's text depends on that value alone (never on the rest of its column), so a column
formatted at once and the same values formatted one by one (:func:`format_number`) give the same
bytes:

- integers (and ``time`` columns given as int64 ns, printed as seconds with 9 decimals, exact)
  print exactly; booleans as 0 / 1;
- a finite float x with |x| < 1e15 prints in fixed point with ``min(12, 15 - d)`` decimals, d =
  the digits of its integer part, trailing zeros (and a bare point) removed: 15 significant
  digits for |x| >= 1000 (a double holds 15.95), 12 decimals below, so ``0.021000000000000001``
  prints as ``0.021``: the same text as ``f'{x:.{decimals}f}'`` with the zeros stripped (the
  exact binary value rounded half-to-even, see :func:`_scaled`); ``-0`` prints as ``0``;
- NaN, infinities and |x| >= 1e15 print as Python's ``repr`` (``nan``, ``inf``, ``1e+15``).

A cell is an (n, W) uint8 array, row k = the text of value k with unused bytes set to ``PAD``
(0xFF, a byte that UTF-8 text never holds). :func:`write_rows` puts cells side by side and drops
the padding with one boolean compress per block of rows (no Python loop over rows).
"""

from typing import List, Sequence, Tuple, Union

import numpy as np

_LUT32 = np.frombuffer(b''.join(f'{i:04d}'.encode() for i in range(10000)), dtype=np.uint32)  # 4 ASCII digits
_POW10 = np.array([10 ** k for k in range(19)], dtype=np.int64)
_POW10F = _POW10.astype(np.float64)
MAX_FIXED = 10 ** 15
MAX_DECIMALS = 12
SIGNIFICANT = 15

PAD = 0xFF
Cell = np.ndarray  # (n, W) uint8 text, PAD where unused


def _digits(q: np.ndarray, width: int) -> np.ndarray:
    """Zero-padded decimal digits (ASCII, (n, width) uint8) of non-negative int64 ``q``."""
    groups = (width + 3) // 4
    out = np.empty((q.size, groups), dtype=np.uint32)
    x = q
    for g in range(groups - 1, -1, -1):
        x, r = np.divmod(x, 10000)
        out[:, g] = _LUT32[r]
    return out.view(np.uint8).reshape(q.size, 4 * groups)[:, 4 * groups - width:]


def _count_digits(x: np.ndarray, most: int) -> np.ndarray:
    """Decimal digits of non-negative int64 ``x`` (1 for 0), at most ``most``."""
    return np.searchsorted(_POW10[1:most], x, side='right') + 1


def fixed_cell(q: np.ndarray, decimals: Union[int, np.ndarray]) -> Cell:
    """Cells for int64 ``q`` meaning ``q / 10**decimals`` (``decimals``: one for the column or
    one per value): sign, integer digits without leading zeros, and (if any is non-zero) a point
    and the fraction without trailing zeros."""
    q = np.asarray(q, dtype=np.int64)
    n = q.size
    neg = q < 0
    a = np.abs(q)
    per_value = np.ndim(decimals) > 0
    top = int(np.max(decimals)) if (per_value and n) else (0 if per_value else int(decimals))
    if top:
        if per_value:
            scale = _POW10[decimals]
            ip = (a / scale).astype(np.int64)         # float quotient, then made exact below
            fp = a - ip * scale
            low = fp < 0
            ip -= low
            fp += scale * low
            high = fp >= scale
            ip += high
            fp -= scale * high
            fp *= _POW10[top - np.asarray(decimals)]     # the fraction as ``top`` digits
        else:
            ip, fp = np.divmod(a, _POW10[top])
    else:
        ip, fp = a, None
    int_width = len(str(int(ip.max()))) if n else 1
    width = 1 + int_width + (1 + top if top else 0)
    cell = np.empty((n, width), dtype=np.uint8)
    cell[:, 0] = ord('-') | _pad(~neg)
    ndig = _count_digits(ip, int_width + 1)
    cell[:, 1:1 + int_width] = _digits(ip, int_width) | _pad(np.arange(int_width - 1, -1, -1)[None, :] >= ndig[:, None])
    if top:
        frac = _digits(fp, top)
        nonzero = frac != ord('0')
        keep = np.where(fp > 0, top - np.argmax(nonzero[:, ::-1], axis=1), 0)   # digits up to the last non-zero
        cell[:, 1 + int_width] = ord('.') | _pad(keep == 0)
        cell[:, 2 + int_width:] = frac | _pad(np.arange(top)[None, :] >= keep[:, None])
    return cell


def _pad(unused: np.ndarray) -> np.ndarray:
    """PAD where ``unused`` (bool), else 0: OR-ed into text bytes (cheaper than np.where)."""
    return unused.view(np.uint8) * np.uint8(PAD)


def text_cell(texts: Sequence[str]) -> Cell:
    """Cells from Python strings (quoted as CSV needs)."""
    encoded = [_quote(t).encode('utf-8') for t in texts]
    width = max((len(e) for e in encoded), default=0) or 1
    cell = np.full((len(encoded), width), PAD, dtype=np.uint8)
    for k, e in enumerate(encoded):
        cell[k, :len(e)] = np.frombuffer(e, dtype=np.uint8)
    return cell


def constant_cell(text: str, n: int) -> Cell:
    e = np.frombuffer(_quote(text).encode('utf-8') or bytes([PAD]), dtype=np.uint8)
    return np.broadcast_to(e, (n, e.size))


def _quote(text: str) -> str:
    if any(c in text for c in ',"\n\r'):
        return '"' + text.replace('"', '""') + '"'
    return text


def side_by_side(first: Cell, second: Cell, use_second: np.ndarray) -> Cell:
    """Row k from ``second`` where ``use_second[k]``, else from ``first`` (same n)."""
    return np.concatenate([np.where(use_second[:, None], PAD, first), np.where(use_second[:, None], second, PAD)],
                          axis=1).astype(np.uint8)


_SPLIT = 134217729.0  # 2**27 + 1: Dekker's split of a double into two 26-bit halves


def _scaled(v: np.ndarray, decimals: np.ndarray) -> np.ndarray:
    """int64 ``v * 10**decimals`` rounded exactly (half to even, as Python's float formatting):
    the float product is rounded, then corrected by its exact error (Dekker's two-product)
    where that error moves it across a half. Needs |v * 10**decimals| < 2**52."""
    p = _POW10F[decimals]
    prod = v * p
    q = np.rint(prod)
    s = prod - q                                             # exact, |s| <= 0.5
    c = _SPLIT * v
    vh = c - (c - v)
    vl = v - vh
    c = _SPLIT * p
    ph = c - (c - p)
    pl = p - ph
    err = ((vh * ph - prod) + vh * pl + vl * ph) + vl * pl   # v * p == prod + err exactly
    above = (s - 0.5) + err                                  # sign of (exact - q - 0.5); exact near 0.5
    below = (s + 0.5) + err                                  # sign of (exact - q + 0.5)
    q = q.astype(np.int64)
    odd = (q & 1).astype(bool)
    return q + ((above > 0) | ((above == 0) & odd)) - ((below < 0) | ((below == 0) & odd))


def _float_cell(v: np.ndarray) -> Cell:
    """Cells for a float64 column (see module docstring)."""
    mag = np.abs(v)
    regular = mag < MAX_FIXED          # False for NaN and infinities too
    if not regular.all():
        odd = ~regular
        fixed = _float_cell(np.where(regular, v, 0.0))
        texts = [repr(float(x)) if bad else '' for x, bad in zip(v, odd)]
        return side_by_side(fixed, text_cell(texts), odd)
    decimals = np.minimum(MAX_DECIMALS, SIGNIFICANT - _count_digits(mag.astype(np.int64), SIGNIFICANT + 1))
    return fixed_cell(_scaled(v, decimals), decimals)


def number_cell(values: np.ndarray) -> Cell:
    """Cells for a numeric or boolean column (see module docstring)."""
    values = np.asarray(values)
    n = values.size
    if n > 1 and np.all(values == values[0]) and not (values.dtype.kind == 'f' and np.isnan(values[0])):
        return constant_cell(format_number(values[0]), n)
    if values.dtype.kind == 'b':
        return fixed_cell(values.astype(np.int64), 0)
    if values.dtype.kind in 'iu':
        wide = values.max() >= np.uint64(1 << 63) if values.dtype.kind == 'u' else values.min() == -2 ** 63
        if values.size and wide:   # beyond what |int64| holds
            return text_cell([str(int(v)) for v in values])
        return fixed_cell(values.astype(np.int64), 0)
    return _float_cell(values.astype(np.float64))


def joined_cells(cell: Cell, n: int, k: int) -> Cell:
    """The (n * k)-row ``cell`` of k columns in row order (row r, column j at r * k + j) as one
    n-row cell holding the k texts with ``,`` between them."""
    width = cell.shape[1] + 1
    out = np.empty((n * k, width), dtype=np.uint8)
    out[:, :-1] = cell
    out[:, -1] = ord(',')
    return out.reshape(n, k * width)[:, :-1]


def time_cell(ns: np.ndarray) -> Cell:
    """Seconds with 9 decimals from int64 nanoseconds (exact)."""
    return fixed_cell(np.asarray(ns, dtype=np.int64), 9)


def cell_texts(cell: Cell) -> List[str]:
    """The text of each row of a cell."""
    return [bytes(row[row != PAD]).decode('utf-8') for row in np.asarray(cell)]


def format_number(value) -> str:
    """One value exactly as :func:`number_cell` prints it in a column."""
    if isinstance(value, (bool, np.bool_)):
        return '1' if value else '0'
    if isinstance(value, (int, np.integer)):
        return str(int(value))
    return cell_texts(_float_cell(np.array([float(value)])))[0]


def write_rows(out, cells: List[Cell], block: int = 50_000) -> None:
    """Write rows (one cell per column, same n) to the binary file ``out``, ``,`` between
    cells and ``\\n`` after each row."""
    if not cells:
        return
    n = cells[0].shape[0]
    widths = [c.shape[1] + 1 for c in cells]
    total = sum(widths)
    for lo in range(0, n, block):
        hi = min(n, lo + block)
        rows = np.empty((hi - lo, total), dtype=np.uint8)
        at = 0
        for k, (cell, width) in enumerate(zip(cells, widths)):
            rows[:, at:at + width - 1] = cell[lo:hi]
            rows[:, at + width - 1] = ord('\n') if k == len(cells) - 1 else ord(',')
            at += width
        out.write(rows[rows != PAD])
