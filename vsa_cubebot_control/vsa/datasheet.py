"""Datasheet curves (preset -> stiffness) and the preset lookup built on them.

A curve is a table of (preset in rad, stiffness in Nm/rad) points, both strictly increasing. It is
interpolated both ways with a monotone piecewise-cubic Hermite interpolant (PCHIP, Fritsch-Carlson
derivatives as in scipy's ``PchipInterpolator``): exact at the table points, monotone between them.
The inverse (stiffness -> preset) inverts the *same* cubic segment by segment, so that
``curve.stiffness(curve.preset(s)) == s`` to rounding.

:class:`PresetLookup` adds the module's usable stiffness range (requests outside it are clamped and
flagged, never silently), the module's preset limit, and a load-aware lookup that uses the elastic
model to account for the stiffness increase of a deflected shaft.
"""

from __future__ import annotations

import csv
import io
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Optional, Tuple, Union

import numpy as np

from ..errors import ConfigError, InputError
from . import elastic
from .elastic import ArrayLike, ElasticParams

#: Header written to and expected (by prefix) in curve CSV files.
CSV_HEADER = ('preset_rad', 'stiffness_Nm_per_rad')


def _pchip_slopes(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """Fritsch-Carlson / Fritsch-Butland derivatives of the monotone cubic through (x, y)."""
    h = np.diff(x)
    delta = np.diff(y) / h
    n = x.size
    d = np.zeros(n)
    if n == 2:
        d[:] = delta[0]
        return d
    same_sign = delta[:-1] * delta[1:] > 0.0
    w1 = 2.0 * h[1:] + h[:-1]
    w2 = h[1:] + 2.0 * h[:-1]
    with np.errstate(divide='ignore', invalid='ignore'):
        harmonic = (w1 + w2) / (w1 / delta[:-1] + w2 / delta[1:])
    d[1:-1] = np.where(same_sign, harmonic, 0.0)

    def end(h0: float, h1: float, m0: float, m1: float) -> float:
        value = ((2.0 * h0 + h1) * m0 - h0 * m1) / (h0 + h1)
        if np.sign(value) != np.sign(m0):
            return 0.0
        if np.sign(m0) != np.sign(m1) and abs(value) > 3.0 * abs(m0):
            return 3.0 * m0
        return value

    d[0] = end(h[0], h[1], delta[0], delta[1])
    d[-1] = end(h[-1], h[-2], delta[-1], delta[-2])
    return d


class MonotoneCubic:
    """PCHIP interpolant of strictly increasing ``x`` -> strictly increasing ``y``, invertible.

    Coefficients are precomputed: on segment ``j``, ``y = c0 + c1 s + c2 s^2 + c3 s^3`` with
    ``s = x - x[j]``. Evaluation and inversion are vectorised; inputs must lie inside the table
    (callers clamp first).
    """

    def __init__(self, x: np.ndarray, y: np.ndarray):
        self.x = np.array(x, dtype=float)
        self.y = np.array(y, dtype=float)
        h = np.diff(self.x)
        delta = np.diff(self.y) / h
        d = _pchip_slopes(self.x, self.y)
        self._h = h
        self._c0 = self.y[:-1]
        self._c1 = d[:-1]
        self._c2 = (3.0 * delta - 2.0 * d[:-1] - d[1:]) / h
        self._c3 = (d[:-1] + d[1:] - 2.0 * delta) / (h * h)
        # Initial guesses of the inverse: PCHIP through the swapped table (also monotone).
        d_inv = _pchip_slopes(self.y, self.x)
        hy = np.diff(self.y)
        slope_inv = np.diff(self.x) / hy
        self._i1 = d_inv[:-1]
        self._i2 = (3.0 * slope_inv - 2.0 * d_inv[:-1] - d_inv[1:]) / hy
        self._i3 = (d_inv[:-1] + d_inv[1:] - 2.0 * slope_inv) / (hy * hy)
        self._last = self.x.size - 2

    def __call__(self, x: ArrayLike) -> np.ndarray:
        x = np.asarray(x, dtype=float)
        j = np.clip(np.searchsorted(self.x, x, side='right') - 1, 0, self._last)
        s = x - self.x[j]
        y = self._c0[j] + s * (self._c1[j] + s * (self._c2[j] + s * self._c3[j]))
        return np.where(x == self.x[-1], self.y[-1], y)  # exact at the last node too

    def inverse(self, y: ArrayLike, tol: float = 1e-13) -> np.ndarray:
        """x such that ``self(x) == y`` (inverting the same cubic on the segment holding ``y``)."""
        y = np.asarray(y, dtype=float)
        j = np.clip(np.searchsorted(self.y, y, side='right') - 1, 0, self._last)
        r = y - self.y[j]
        h = self._h[j]
        s = r * (self._i1[j] + r * (self._i2[j] + r * self._i3[j]))
        s = np.clip(s, 0.0, h)
        c0, c1, c2, c3 = self._c0[j], self._c1[j], self._c2[j], self._c3[j]
        scale = tol * (1.0 + np.abs(y))
        for _ in range(4):  # Newton from a guess that is already close: quadratic convergence
            f = c0 + s * (c1 + s * (c2 + s * c3)) - y
            df = c1 + s * (2.0 * c2 + 3.0 * s * c3)
            with np.errstate(divide='ignore', invalid='ignore'):
                step = np.where(f == 0.0, 0.0, f / df)
            s = np.clip(np.where(np.isfinite(step), s - step, 0.5 * h), 0.0, h)
        f = c0 + s * (c1 + s * (c2 + s * c3)) - y
        bad = np.abs(f) > scale
        if np.any(bad):  # rare (flat end derivative): finish those points by bisection
            s = np.array(s, dtype=float, copy=True)
            s = np.atleast_1d(s)
            idx = np.flatnonzero(np.atleast_1d(bad))
            jb = np.atleast_1d(j)[idx]
            yb = np.atleast_1d(y)[idx]
            lo = np.zeros(idx.size)
            hi = self._h[jb].copy()
            for _ in range(80):
                mid = 0.5 * (lo + hi)
                fm = self._c0[jb] + mid * (self._c1[jb] + mid * (self._c2[jb] + mid * self._c3[jb])) - yb
                lo = np.where(fm < 0.0, mid, lo)
                hi = np.where(fm < 0.0, hi, mid)
            s[idx] = 0.5 * (lo + hi)
            s = s.reshape(np.shape(y))
        return np.where(y == self.y[-1], self.x[-1], self.x[j] + s)


@dataclass(frozen=True, eq=False)
class DatasheetCurve:
    """A preset (rad) -> stiffness (Nm/rad) table, strictly increasing in both, >= 2 points."""

    presets: np.ndarray
    stiffness_values: np.ndarray
    source: str = '<memory>'

    def __post_init__(self) -> None:
        p = np.array(self.presets, dtype=float).ravel()
        s = np.array(self.stiffness_values, dtype=float).ravel()
        if p.size != s.size:
            raise InputError('curve', f'{p.size} presets, {s.size} stiffness values', 'equal lengths')
        if p.size < 2:
            raise InputError('curve', f'{p.size} point(s)', 'at least 2 points', self.source)
        if not (np.all(np.isfinite(p)) and np.all(np.isfinite(s))):
            raise InputError('curve', 'non-finite values', 'finite presets and stiffness', self.source)
        if np.any(np.diff(p) <= 0) or np.any(np.diff(s) <= 0):
            raise InputError('curve', 'a non-increasing step', 'strictly increasing preset and stiffness',
                             self.source)
        if np.any(s <= 0):
            raise InputError('curve stiffness', float(s.min()), '> 0 Nm/rad', self.source)
        p.setflags(write=False)
        s.setflags(write=False)
        object.__setattr__(self, 'presets', p)
        object.__setattr__(self, 'stiffness_values', s)
        object.__setattr__(self, '_cubic', MonotoneCubic(p, s))

    @property
    def preset_range(self) -> Tuple[float, float]:
        """(lowest, highest) preset of the table, rad."""
        return float(self.presets[0]), float(self.presets[-1])

    @property
    def stiffness_range(self) -> Tuple[float, float]:
        """(lowest, highest) stiffness of the table, Nm/rad."""
        return float(self.stiffness_values[0]), float(self.stiffness_values[-1])

    def stiffness(self, preset: ArrayLike) -> np.ndarray:
        """Stiffness (Nm/rad) at ``preset`` (rad); presets outside the table raise :class:`InputError`."""
        preset = np.asarray(preset, dtype=float)
        lo, hi = self.preset_range
        if np.any(~np.isfinite(preset)) or np.any(preset < lo) or np.any(preset > hi):
            raise InputError('preset', preset, f'[{lo:.6g}, {hi:.6g}] rad (the table of {self.source})')
        return self._cubic(preset)

    def preset(self, stiffness: ArrayLike) -> np.ndarray:
        """Preset (rad) giving ``stiffness`` (Nm/rad); values outside the table raise :class:`InputError`."""
        stiffness = np.asarray(stiffness, dtype=float)
        lo, hi = self.stiffness_range
        if np.any(~np.isfinite(stiffness)) or np.any(stiffness < lo) or np.any(stiffness > hi):
            raise InputError('stiffness', stiffness, f'[{lo:.6g}, {hi:.6g}] Nm/rad (the table of {self.source})')
        return self._cubic.inverse(stiffness)

    def stiffness_unchecked(self, preset: np.ndarray) -> np.ndarray:
        """:meth:`stiffness` without range checks (caller guarantees the table range)."""
        return self._cubic(preset)

    def preset_unchecked(self, stiffness: np.ndarray) -> np.ndarray:
        """:meth:`preset` without range checks (caller guarantees the table range)."""
        return self._cubic.inverse(stiffness)


def curve_from_model(params: ElasticParams, presets: ArrayLike, source: str = '<model>') -> DatasheetCurve:
    """The zero-load stiffness of the elastic model sampled at ``presets`` (rad)."""
    presets = np.asarray(presets, dtype=float)
    return DatasheetCurve(presets, elastic.stiffness_at_preset(params, presets), source)


def parse_curve(text: str, source: str = '<text>') -> DatasheetCurve:
    """Parse curve CSV text: ``#`` comment lines, one header line, then ``preset,stiffness`` rows.

    Any problem raises :class:`ConfigError` with ``source``, the 1-based line number and the reason.
    """
    header_seen = False
    header_line = None
    presets = []
    values = []
    lines = []
    reader = csv.reader(io.StringIO(text))
    for row in reader:
        line = reader.line_num
        if not row or all(not cell.strip() for cell in row) or row[0].lstrip().startswith('#'):
            continue
        cells = [cell.strip() for cell in row]
        if not header_seen:
            names = [c.lower() for c in cells]
            if len(names) != 2 or not names[0].startswith('preset') or not names[1].startswith('stiffness'):
                raise ConfigError(source, f'expected the header "{",".join(CSV_HEADER)}", got {",".join(cells)!r}',
                                  line)
            header_seen = True
            header_line = line
            continue
        if len(cells) != 2:
            raise ConfigError(source, f'expected 2 columns (preset, stiffness), got {len(cells)}', line)
        try:
            p, s = float(cells[0]), float(cells[1])
        except ValueError:
            raise ConfigError(source, f'not a number in {",".join(cells)!r}', line) from None
        if not (math.isfinite(p) and math.isfinite(s)):
            raise ConfigError(source, f'non-finite value in {",".join(cells)!r}', line)
        if s <= 0.0:
            raise ConfigError(source, f'stiffness must be > 0 Nm/rad, got {s!r}', line)
        if presets and p <= presets[-1]:
            raise ConfigError(source, f'preset {p!r} rad is not above the previous row\'s {presets[-1]!r} '
                              '(presets must be strictly increasing)', line)
        if values and s <= values[-1]:
            raise ConfigError(source, f'stiffness {s!r} Nm/rad is not above the previous row\'s {values[-1]!r} '
                              '(the curve must be strictly increasing, i.e. monotone)', line)
        presets.append(p)
        values.append(s)
        lines.append(line)
    if not header_seen:
        raise ConfigError(source, 'empty curve file (no header line)')
    if len(presets) < 2:
        raise ConfigError(source, f'a curve needs at least 2 points, found {len(presets)}',
                          lines[-1] if lines else header_line)
    return DatasheetCurve(np.array(presets), np.array(values), source)


def load_curve(path: Union[str, Path]) -> DatasheetCurve:
    """Read a curve CSV file (see :func:`parse_curve`)."""
    path = Path(path)
    try:
        text = path.read_text(encoding='utf-8-sig')   # tolerate the BOM spreadsheet programs write
    except OSError as exc:
        raise ConfigError(str(path), f'cannot read curve: {exc.strerror or exc}') from None
    except UnicodeDecodeError as exc:
        raise ConfigError(str(path), f'not UTF-8 text: {exc.reason}') from None
    return parse_curve(text, str(path))


def format_curve(curve: DatasheetCurve, comments: Tuple[str, ...] = ()) -> str:
    """CSV text of ``curve`` (the format :func:`parse_curve` reads), with ``# comment`` lines first."""
    out = [f'# {c}' for c in comments]
    out.append(','.join(CSV_HEADER))
    out += [f'{p:.6f},{s:.6f}' for p, s in zip(curve.presets, curve.stiffness_values)]
    return '\n'.join(out) + '\n'


@dataclass(frozen=True, eq=False)
class LookupResult:
    """Result of a preset lookup, one entry per requested point (shapes follow the request).

    ``preset`` (rad) to command; ``stiffness`` (Nm/rad) that preset gives (at equilibrium for the
    plain lookup, at the loaded shaft for the load-aware one); ``clamped`` is True where the
    request was outside what the module can do (usable range, or not reachable under that load)
    and was clamped; ``deflection`` (rad) is the shaft deflection ``q - eq`` (zero for the plain
    lookup).
    """

    preset: np.ndarray
    stiffness: np.ndarray
    clamped: np.ndarray
    deflection: np.ndarray

    @property
    def any_clamped(self) -> bool:
        """True when at least one request was clamped."""
        return bool(np.any(self.clamped))


class PresetLookup:
    """Stiffness <-> preset for one module: datasheet curve + usable range + preset limit + model.

    ``usable_min``/``usable_max`` (Nm/rad) are the module's usable range (the stiffness optimiser's
    bounds). The curve must cover it, and the preset needed for ``usable_max`` must not exceed
    ``preset_limit`` (rad); otherwise :class:`ConfigError` (the configuration cannot deliver the
    range the optimiser plans with: fail loudly at load rather than clamp silently later).
    """

    def __init__(self, curve: DatasheetCurve, usable_min: float, usable_max: float,
                 params: ElasticParams = elastic.PARAMS_A, preset_limit: Optional[float] = None,
                 source: str = '<lookup>'):
        if not (math.isfinite(usable_min) and math.isfinite(usable_max) and 0.0 < usable_min < usable_max):
            raise ConfigError(source, f'usable stiffness range [{usable_min}, {usable_max}] must satisfy '
                              '0 < min < max')
        lo, hi = curve.stiffness_range
        if usable_min < lo or usable_max > hi:
            raise ConfigError(source, f'the curve {curve.source} covers {lo:.4g}..{hi:.4g} Nm/rad, which does not '
                              f'contain the usable range {usable_min:.4g}..{usable_max:.4g} Nm/rad')
        self.curve = curve
        self.usable_min = float(usable_min)
        self.usable_max = float(usable_max)
        self.params = params
        self.preset_min = float(curve.preset_unchecked(np.array(usable_min)))
        self.preset_max = float(curve.preset_unchecked(np.array(usable_max)))
        if preset_limit is not None:
            if self.preset_max > preset_limit + 1e-12:
                raise ConfigError(source, f'preset limit {preset_limit:.4f} rad cannot reach the usable maximum '
                                  f'{usable_max:.4g} Nm/rad, which needs a preset of {self.preset_max:.4f} rad '
                                  f'(curve {curve.source}); raise the preset limit (calibration) or lower '
                                  'usable_stiffness_max')
        self.preset_limit = float(preset_limit) if preset_limit is not None else curve.preset_range[1]
        # Highest preset the load-aware lookup may command: table end and preset limit.
        self._preset_top = min(self.preset_limit, curve.preset_range[1])

    #: Relative tolerance at the range bounds: a solver's rounding (3.35 - 1e-12) is not a request
    #: outside the range and is not flagged (it is still clipped).
    BOUND_TOL = 1e-9

    def _outside(self, s: np.ndarray) -> np.ndarray:
        return (s < self.usable_min * (1.0 - self.BOUND_TOL)) | (s > self.usable_max * (1.0 + self.BOUND_TOL))

    # -- plain lookup -------------------------------------------------------------------------
    def preset(self, stiffness: ArrayLike, strict: bool = False) -> LookupResult:
        """Preset for each requested stiffness (Nm/rad) at equilibrium, from the datasheet curve.

        Requests outside the usable range are clamped to it and flagged in ``clamped``; with
        ``strict=True`` they raise :class:`InputError` instead. NaN raises.
        """
        s = np.asarray(stiffness, dtype=float)
        if np.any(np.isnan(s)):
            raise InputError('stiffness', stiffness, 'numbers (got NaN)')
        clamped = self._outside(s)
        if strict and np.any(clamped):
            raise InputError('stiffness', s[clamped].tolist() if s.ndim else float(s),
                             f'[{self.usable_min}, {self.usable_max}] Nm/rad (usable range)')
        used = np.clip(s, self.usable_min, self.usable_max)
        preset = self.curve.preset_unchecked(used)
        return LookupResult(preset, used, clamped, np.zeros_like(used))

    def stiffness(self, preset: ArrayLike) -> np.ndarray:
        """Datasheet stiffness (Nm/rad) at ``preset`` (rad) at equilibrium."""
        return self.curve.stiffness(preset)

    # -- load-aware lookup --------------------------------------------------------------------
    def loaded_stiffness(self, preset: ArrayLike, tau_ext: ArrayLike) -> np.ndarray:
        """Stiffness (Nm/rad) at the shaft deflected by ``tau_ext`` (Nm) at ``preset`` (rad).

        The zero-load stiffness comes from the curve; the model supplies the increase with load as
        the ratio ``model(preset, tau) / model(preset, 0)``. For symmetric springs this is exactly
        ``sqrt(curve(preset)^2 + (a tau)^2)``.
        """
        preset = np.asarray(preset, dtype=float)
        tau = np.asarray(tau_ext, dtype=float)
        base = self.curve.stiffness(preset)
        if self.params.is_symmetric:
            return np.sqrt(base * base + (self.params.a1 * tau) ** 2)
        return base * (elastic.stiffness_at_preset(self.params, preset, tau)
                       / elastic.stiffness_at_preset(self.params, preset, 0.0))

    def preset_under_load(self, stiffness: ArrayLike, tau_ext: ArrayLike, strict: bool = False,
                          method: str = 'auto') -> LookupResult:
        """Preset whose stiffness at the shaft deflected by ``tau_ext`` (Nm) equals ``stiffness`` (Nm/rad).

        The request is first clamped to the usable range (flagged); the preset is then searched
        over the curve's table up to the preset limit. A request that cannot be met under that
        load (the load alone stiffens the module beyond it, or beyond the top preset) gets the
        nearest preset and is flagged. ``method``: 'auto' (closed form for symmetric springs,
        numeric otherwise), 'closed' or 'numeric' (bisection on the preset; any springs).
        """
        s = np.asarray(stiffness, dtype=float)
        tau = np.asarray(tau_ext, dtype=float)
        if np.any(np.isnan(s)) or np.any(~np.isfinite(tau)):
            raise InputError('stiffness / torque', (stiffness, tau_ext), 'finite numbers')
        s, tau = np.broadcast_arrays(s, tau)
        clamped = self._outside(s)
        if strict and np.any(clamped):
            raise InputError('stiffness', s[clamped].tolist() if s.ndim else float(s),
                             f'[{self.usable_min}, {self.usable_max}] Nm/rad (usable range)')
        target = np.clip(s, self.usable_min, self.usable_max)
        p_lo = self.curve.preset_range[0]
        p_hi = self._preset_top
        if method == 'auto':
            method = 'closed' if self.params.is_symmetric else 'numeric'
        if method == 'closed':
            if not self.params.is_symmetric:
                raise InputError('method', method, "'numeric' for asymmetric springs")
            a = self.params.a1
            s_lo, s_hi = self.curve.stiffness_range[0], float(self.curve.stiffness_unchecked(np.array(p_hi)))
            base_sq = target ** 2 - (a * tau) ** 2  # curve stiffness needed at zero load, squared
            base = np.sqrt(np.maximum(base_sq, 0.0))
            unreachable = (base_sq < s_lo ** 2) | (base > s_hi)
            preset = self.curve.preset_unchecked(np.clip(base, s_lo, s_hi))
        elif method == 'numeric':
            lo = np.full(target.shape, p_lo)
            hi = np.full(target.shape, p_hi)
            f_lo = self.loaded_stiffness(lo, tau) - target
            f_hi = self.loaded_stiffness(hi, tau) - target
            unreachable = (f_lo > 0.0) | (f_hi < 0.0)
            for _ in range(60):
                mid = 0.5 * (lo + hi)
                below = self.loaded_stiffness(mid, tau) < target
                lo = np.where(below, mid, lo)
                hi = np.where(below, hi, mid)
            preset = np.where(f_lo > 0.0, p_lo, np.where(f_hi < 0.0, p_hi, 0.5 * (lo + hi)))
        else:
            raise InputError('method', method, "'auto', 'closed' or 'numeric'")
        clamped = clamped | unreachable
        if strict and np.any(unreachable):
            raise InputError('stiffness under load', s[unreachable].tolist() if s.ndim else float(s),
                             'a stiffness the module can reach under that torque')
        achieved = self.loaded_stiffness(preset, tau)
        deflection = elastic.deflection_at_preset(self.params, preset, tau)
        return LookupResult(preset, achieved, clamped, deflection)

    def plain_lookup_error(self, stiffness: ArrayLike, tau_ext: ArrayLike) -> np.ndarray:
        """Stiffness (Nm/rad) actually obtained under ``tau_ext`` (Nm) with the plain preset, minus the request."""
        plain = self.preset(stiffness)
        return self.loaded_stiffness(plain.preset, tau_ext) - plain.stiffness
