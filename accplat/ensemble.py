"""Ensembles: what M members of one config say together (docs/model.md, "Ensembles").

With common random numbers (accplat.random) member m of a sweep sees the same noise in every cell, so each member
is a deterministic system of its own and a cell's members are M independent draws of the noise. A verdict becomes a
probability, estimated by the share of members with it and given with Wilson's score interval; a number (a
boundary, the smallest headway) becomes its quantiles over the members. The summaries are declared here once.
"""

from __future__ import annotations

import numpy as np

# The quantiles an ensemble reports, as fractions, and the suffix of their columns (min_headway_q05, ...)
QUANTILES = (0.05, 0.5, 0.95)
Z_95 = 1.959963984540054  # the standard normal's 97.5 % point: two-sided 95 %


def quantile_suffix(q: float) -> str:
    """The column suffix of quantile q: 0.05 -> 'q05', 0.5 -> 'q50', 0.95 -> 'q95'."""
    return f"q{round(100 * q):02d}"


def wilson(successes, trials, z: float = Z_95) -> tuple[np.ndarray, np.ndarray]:
    """Wilson's score interval for a binomial proportion (E. B. Wilson, J. Am. Stat. Assoc. 22 (1927) 209): the
    p with |k - n p| <= z sqrt(n p (1 - p)), i.e. (p^ + z^2/2n -+ z sqrt(p^(1 - p^)/n + z^2/4n^2)) / (1 + z^2/n).
    Unlike the normal approximation it stays inside [0, 1] and is not empty at k = 0 or k = n. Arrays broadcast."""
    k = np.asarray(successes, dtype=float)
    n = np.asarray(trials, dtype=float)
    if np.any(n < 1) or np.any(k < 0) or np.any(k > n):
        raise ValueError("wilson needs 0 <= successes <= trials and trials >= 1")
    p = k / n
    z2 = z * z
    centre = (p + z2 / (2 * n)) / (1 + z2 / n)
    half = z * np.sqrt(p * (1 - p) / n + z2 / (4 * n * n)) / (1 + z2 / n)
    # at k = 0 (k = n) the end is 0 (1) exactly; the closed form leaves a rounding error of ~1e-17 there
    low = np.where(k == 0, 0.0, np.clip(centre - half, 0.0, 1.0))
    high = np.where(k == n, 1.0, np.clip(centre + half, 0.0, 1.0))
    return low, high


def probability_columns(unsafe: np.ndarray, prefix: str = "collision") -> dict[str, np.ndarray]:
    """Per cell, from a (cells, members) boolean array: the share of members with the verdict and its Wilson 95 %
    interval, as {prefix}_probability, {prefix}_probability_low, {prefix}_probability_high."""
    unsafe = np.asarray(unsafe, dtype=bool)
    k, n = unsafe.sum(axis=1), unsafe.shape[1]
    low, high = wilson(k, np.full(k.shape, n))
    return {f"{prefix}_probability": k / n, f"{prefix}_probability_low": low, f"{prefix}_probability_high": high}


def quantile_columns(name: str, values: np.ndarray) -> dict[str, np.ndarray]:
    """Per cell, from a (cells, members) array: its QUANTILES over the members (linear interpolation between order
    statistics, numpy's default; NaN members, e.g. a boundary not found, are left out)."""
    values = np.asarray(values, dtype=float)
    out = {}
    for q in QUANTILES:
        with np.errstate(all="ignore"):
            col = np.full(values.shape[0], np.nan)
            ok = ~np.isnan(values).all(axis=1)
            if ok.any():
                col[ok] = np.nanquantile(values[ok], q, axis=1)
        out[f"{name}_{quantile_suffix(q)}"] = col
    return out


def member_boundary(table, q: str, row_max: float) -> np.ndarray:
    """A boundary kind's quantile `q` ('q05', 'q50', 'q95') of its members' boundaries per column, with the columns
    where every member collides up to row_max at row_max (they have no boundary below it) and NaN where no member
    has one."""
    all_top = table["members_colliding_to_row_max"].to_numpy() == table["members"].to_numpy()
    return np.where(all_top, row_max, table[f"boundary_{q}"].to_numpy())
