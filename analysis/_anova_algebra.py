"""The linear algebra under the ANOVA (``analysis.anova``): orthonormal within-subject
contrasts, sum-coded between-subject terms, hypothesis SSP matrices, Mauchly's test and the
Greenhouse–Geisser and Huynh–Feldt epsilons, as car::Anova computes them."""

from __future__ import annotations

import functools
import itertools
from collections.abc import Sequence

import numpy as np
from scipy import special


def orthonormal_contrasts(levels: int) -> np.ndarray:
    """An orthonormal basis (levels × levels-1) of the contrasts orthogonal to the mean."""
    helmert = np.zeros((levels, levels - 1))
    for j in range(1, levels):
        helmert[:j, j - 1] = 1.0
        helmert[j, j - 1] = -j
    return helmert / np.linalg.norm(helmert, axis=0)


@functools.lru_cache(maxsize=256)
def within_transform(levels: tuple[int, ...], subset: tuple[int, ...]) -> np.ndarray:
    """Kronecker product: contrasts for factors in ``subset``, the normalised mean otherwise."""
    m = np.ones((1, 1))
    for i, n in enumerate(levels):
        part = orthonormal_contrasts(n) if i in subset else np.full((n, 1), 1 / np.sqrt(n))
        m = np.kron(m, part)
    m.setflags(write=False)  # cached: shared between calls
    return m


def f_sf(F, df1, df2):
    """Upper tail of the F distribution (scipy.special directly: the stats wrapper is slow)."""
    return special.fdtrc(df1, df2, F)


def sum_coding(levels: int) -> np.ndarray:
    """R's contr.sum: levels × (levels-1), last level -1."""
    return np.vstack([np.eye(levels - 1), -np.ones((1, levels - 1))])


def between_terms(n_between: int) -> list[tuple[int, ...]]:
    terms: list[tuple[int, ...]] = [()]
    for r in range(1, n_between + 1):
        terms.extend(itertools.combinations(range(n_between), r))
    return terms


def cell_coding(levels: Sequence[int], terms: list[tuple[int, ...]]) -> tuple[np.ndarray, list]:
    """Rows: between cells (C order); columns: effect-coded terms. Returns (C, column slices)."""
    cells = list(itertools.product(*[range(n) for n in levels])) if levels else [()]
    blocks, slices, start = [], [], 0
    for term in terms:
        cols = []
        for cell in cells:
            row = np.ones(1)
            for f in term:
                row = np.kron(row, sum_coding(levels[f])[cell[f]])
            cols.append(row)
        block = np.array(cols)
        blocks.append(block)
        slices.append(slice(start, start + block.shape[1]))
        start += block.shape[1]
    return np.hstack(blocks), slices


def hypothesis_ssp(A: np.ndarray, means: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """SSP of the hypothesis A·(cell means) = 0 in the cell-means model: S × K × K for the
    S × groups × K cell means of S data sets."""
    am = A @ means
    middle = (A / sizes) @ A.T
    return np.swapaxes(am, -1, -2) @ np.linalg.solve(middle, am)


def mauchly(cov: np.ndarray, df_e: int, n_cells: int):
    """Mauchly's W, χ², df and p as R's mauchly.test (w2 with the total cell count), for
    S × d × d covariances: arrays of S, NaN where the covariance is singular."""
    d = cov.shape[-1]
    eig = np.linalg.eigvalsh(cov)
    singular = eig.min(-1) <= eig.max(-1) * 1e-12  # W would be 0 and p meaningless
    with np.errstate(divide="ignore", invalid="ignore"):
        log_w = np.sum(np.log(eig), -1) - d * np.log(eig.sum(-1) / d)
    rho = 1 - (2 * d**2 + d + 2) / (6 * d * df_e)
    # R uses the number of within cells (not d) in one place of w2; matched on purpose.
    w2 = (
        (d + 2)
        * (d - 1)
        * (d - 2)
        * (2 * d**3 + 6 * d**2 + 3 * n_cells + 2)
        / (288 * (df_e * d * rho) ** 2)
    )
    z = -df_e * rho * log_w
    f = d * (d + 1) // 2 - 1
    p1 = special.chdtrc(f, z)
    p2 = special.chdtrc(f + 4, z)
    p = np.clip(p1 + w2 * (p2 - p1), 0.0, 1.0)
    nan = np.where(singular, np.nan, 1.0)
    return np.exp(log_w) * nan, z * nan, f * nan, p * nan


def epsilons(cov: np.ndarray, df_e: int) -> tuple[np.ndarray, np.ndarray]:
    """Greenhouse–Geisser and Huynh–Feldt ε of S × d × d covariances."""
    d = cov.shape[-1]
    gg = np.trace(cov, axis1=-2, axis2=-1) ** 2 / (d * np.einsum("...ij,...ji->...", cov, cov))
    denom = d * (df_e - d * gg)
    # car/afex/ez (Lecoutre-corrected) Huynh-Feldt; undefined where the denominator is ≤ 0.
    with np.errstate(divide="ignore", invalid="ignore"):
        hf = np.where(denom > 0, ((df_e + 1) * d * gg - 2) / denom, np.nan)
    return gg, hf


def group_means(Y: np.ndarray, group: np.ndarray, sizes: np.ndarray) -> np.ndarray:
    """S × groups × K cell means of S × n × K data."""
    onehot = (group[None, :] == np.arange(len(sizes))[:, None]).astype(float)
    return np.einsum("gn,snk->sgk", onehot, Y) / sizes[:, None]
