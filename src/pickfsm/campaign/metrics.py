"""The statistics the papers report: rates with Wilson 95 % intervals, times as mean ± sd,
Pearson's chi-square test of success against a factor (seed 001 §4.3 reports p = 0.272
across its five categories), and the difference of two rates with Newcombe's interval.

No SciPy: the chi-square tail has a closed form for integer degrees of freedom.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

Z95 = 1.959963984540054  # the standard normal's 97.5 % quantile


@dataclass(frozen=True)
class Rate:
    k: int
    n: int
    low: float
    high: float

    @property
    def value(self) -> float:
        return self.k / self.n if self.n else math.nan

    def text(self) -> str:
        if not self.n:
            return "- (0 trials)"
        return f"{100 * self.value:.1f}% [{100 * self.low:.1f}, {100 * self.high:.1f}] ({self.k}/{self.n})"


def wilson(k: int, n: int, z: float = Z95) -> Rate:
    """The Wilson score interval of k successes in n trials."""
    if not 0 <= k <= n:
        raise ValueError(f"need 0 <= k <= n, got k={k}, n={n}")
    if n == 0:
        return Rate(0, 0, math.nan, math.nan)
    p = k / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    # At k = 0 or k = n the bound is exactly 0 or 1; rounding must not move it off.
    return Rate(k, n, 0.0 if k == 0 else max(0.0, centre - half), 1.0 if k == n else min(1.0, centre + half))


@dataclass(frozen=True)
class Difference:
    value: float
    low: float
    high: float

    def text(self) -> str:
        return f"{100 * self.value:+.1f} pp [{100 * self.low:+.1f}, {100 * self.high:+.1f}]"


def rate_difference(a: Rate, b: Rate) -> Difference:
    """a − b with Newcombe's hybrid score interval (his method 10), built from the two Wilson
    intervals: unlike the Wald interval it stays sane near 0 % and 100 %."""
    d = a.value - b.value
    low = d - math.sqrt((a.value - a.low) ** 2 + (b.high - b.value) ** 2)
    high = d + math.sqrt((a.high - a.value) ** 2 + (b.value - b.low) ** 2)
    return Difference(d, low, high)


@dataclass(frozen=True)
class Spread:
    n: int
    mean: float
    sd: float

    def text(self, unit: str = "s") -> str:
        if not self.n:
            return "-"
        return f"{self.mean:.2f} ± {self.sd:.2f} {unit} (n={self.n})"


def mean_sd(values: Sequence[float]) -> Spread:
    """Mean and sample standard deviation (n − 1), as papers report times."""
    n = len(values)
    if n == 0:
        return Spread(0, math.nan, math.nan)
    mean = math.fsum(values) / n
    sd = math.sqrt(math.fsum((v - mean) ** 2 for v in values) / (n - 1)) if n > 1 else 0.0
    return Spread(n, mean, sd)


@dataclass(frozen=True)
class ChiSquare:
    statistic: float
    dof: int
    p: float

    def text(self) -> str:
        return f"χ²({self.dof}) = {self.statistic:.3f}, p = {self.p:.3f}"


def chi_square_successes(counts: Sequence[tuple[int, int]]) -> ChiSquare | None:
    """Pearson's chi-square test of independence on a groups × (success, failure) table,
    from (successes, trials) per group; None where it is undefined (fewer than two groups,
    or every trial a success, or none)."""
    rows = [(k, n - k) for k, n in counts if n > 0]
    total = sum(a + b for a, b in rows)
    col = (sum(a for a, _ in rows), sum(b for _, b in rows))
    if len(rows) < 2 or 0 in col:
        return None
    stat = 0.0
    for a, b in rows:
        n = a + b
        for observed, column in ((a, col[0]), (b, col[1])):
            expected = n * column / total
            stat += (observed - expected) ** 2 / expected
    dof = len(rows) - 1
    return ChiSquare(stat, dof, chi2_sf(stat, dof))


def chi2_sf(x: float, dof: int) -> float:
    """P(X > x) for X ~ chi-square with `dof` (a positive integer) degrees of freedom."""
    if dof < 1:
        raise ValueError("dof must be a positive integer")
    if x <= 0:
        return 1.0
    half = x / 2
    if dof % 2 == 0:
        # Q = e^(-x/2) Σ_{i<dof/2} (x/2)^i / i!
        term, total = 1.0, 1.0
        for i in range(1, dof // 2):
            term *= half / i
            total += term
        return min(1.0, math.exp(-half) * total)
    # Odd: Q = erfc(√(x/2)) + e^(-x/2) √(2x/π) Σ_{i<(dof-1)/2} x^i / (3·5···(2i+1))
    root = math.sqrt(x)
    term, total = 1.0, 0.0
    for i in range((dof - 1) // 2):
        if i:
            term *= x / (2 * i + 1)
        total += term
    return min(1.0, math.erfc(root / math.sqrt(2)) + math.exp(-half) * math.sqrt(2 * x / math.pi) * total)
