"""The methods of ``shipcosim search`` (docs/search.md) as ask-and-tell over the unit box
``[0, 1]^d`` (each parameter scaled to its box), their state rebuilt from the runs recorded in
the search's database, so that a search resumes where it stopped.

* ``random`` — uniform points, the ``n``-th drawn from a generator seeded with ``(seed, n)``;
* ``cem`` — the cross-entropy method with a Gaussian-mixture sampler (He, Stilwell, Farhood,
  Muniraj 2022): the first batch uniform, then each point from a mixture fitted
  (scikit-learn's ``GaussianMixture``) to the elite of all runs so far (the lowest
  :data:`ELITE` fraction, and every failure), one point in ten uniform (to find other failure
  regions), a batch's points in order of their density under the mixture (the most likely
  run first);
* ``cmaes`` — CMA-ES (``cma``, Hansen's pycma), one generation per batch;
* ``tpe`` — Optuna's tree-structured Parzen estimator (its own sampler on the database).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

METHODS = ("random", "cem", "cmaes", "tpe")
#: the fraction of the runs so far that the cross-entropy method fits its mixture to
ELITE = 0.2
#: the largest number of mixture components
COMPONENTS = 3
#: the share of the cross-entropy method's points drawn uniformly
EXPLORE = 0.1


class Method:
    """Points in the unit box (:meth:`ask`), results back (:meth:`tell`); ``history`` is every
    finished run so far, in order, as ``(batch, point, value)``.  A method whose points do
    not depend on the results so far (:attr:`streams`) is asked for more while a batch is
    still running; the others are asked for a whole batch once the last has finished."""

    streams = False

    def __init__(self, dim: int, seed: int, batch: int) -> None:
        self.dim, self.seed, self.batch = dim, seed, batch

    def replay(self, history: Sequence[tuple[int, NDArray[np.float64], float]]) -> None:
        """Rebuild the state from the runs recorded (resume)."""

    def ask(self, numbers: Sequence[int],
            history: Sequence[tuple[int, NDArray[np.float64], float]]) -> list[NDArray[np.float64]]:
        """One point per trial number in ``numbers``."""
        raise NotImplementedError

    def tell(self, points: Sequence[NDArray[np.float64]], values: Sequence[float]) -> None:
        """A batch's results (``nan`` for a run that failed)."""


class Random(Method):
    streams = True

    def ask(self, numbers: Sequence[int],
            history: Sequence[tuple[int, NDArray[np.float64], float]]) -> list[NDArray[np.float64]]:
        return [np.random.default_rng([self.seed, n]).uniform(size=self.dim) for n in numbers]


class CEM(Method):
    """The cross-entropy method with a Gaussian mixture (module docstring).  scikit-learn
    takes seconds to import: it is imported in the background from the start, while the
    first (uniform) batch runs, not between the first batch and the second with the workers
    idle."""

    def __init__(self, dim: int, seed: int, batch: int) -> None:
        super().__init__(dim, seed, batch)
        import threading

        threading.Thread(target=importlib.import_module, args=("sklearn.mixture",),
                         name="import sklearn").start()

    def ask(self, numbers: Sequence[int],
            history: Sequence[tuple[int, NDArray[np.float64], float]]) -> list[NDArray[np.float64]]:
        done = [(x, v) for _, x, v in history if math.isfinite(v)]
        gmm = self._fit(done) if len(done) >= self.batch else None
        out = []
        for n in numbers:
            rng = np.random.default_rng([self.seed, n])
            if gmm is None or rng.uniform() < EXPLORE:
                out.append(rng.uniform(size=self.dim))
            else:
                out.append(_draw(gmm, rng))
        if gmm is not None and len(out) > 1:
            # most likely first: with fewer workers than candidates, those nearest the elite
            # start first (the batch's points are the same, only their order changes)
            dens = np.asarray(gmm.score_samples(np.array(out)))  # type: ignore[attr-defined]
            out = [out[i] for i in np.argsort(-dens, kind="stable")]
        return out

    def _fit(self, done: list[tuple[NDArray[np.float64], float]]) -> object | None:
        from sklearn.mixture import GaussianMixture

        xs = np.array([x for x, _ in done])
        vs = np.array([v for _, v in done])
        k = max(self.dim + 2, math.ceil(ELITE * len(done)), int((vs < 0).sum()))
        elite = xs[np.argsort(vs, kind="stable")[:min(k, len(done))]]
        m = max(1, min(COMPONENTS, len(elite) // (self.dim + 1)))
        gmm = GaussianMixture(m, covariance_type="full", reg_covar=1e-4,
                              random_state=self.seed % 2**32)
        gmm.fit(elite)
        return gmm


def _draw(gmm: object, rng: np.random.Generator) -> NDArray[np.float64]:
    """A point of the mixture inside the unit box (redrawn up to 50 times, then clipped)."""
    w = np.asarray(gmm.weights_)  # type: ignore[attr-defined]
    means = np.asarray(gmm.means_)  # type: ignore[attr-defined]
    covs = np.asarray(gmm.covariances_)  # type: ignore[attr-defined]
    x = means[0]
    for _ in range(50):
        j = int(rng.choice(len(w), p=w / w.sum()))
        x = rng.multivariate_normal(means[j], covs[j])
        if np.all((x >= 0.0) & (x <= 1.0)):
            return np.asarray(x, dtype=np.float64)
    return np.clip(x, 0.0, 1.0).astype(np.float64)


class CMAES(Method):
    """CMA-ES through pycma: a generation per batch of ``batch`` points, started at the box's
    centre with a step of 0.3 of it."""

    def __init__(self, dim: int, seed: int, batch: int) -> None:
        super().__init__(dim, seed, batch)
        import cma

        opts = {"bounds": [0.0, 1.0], "seed": seed % 2**32 + 1, "popsize": max(batch, 2),
                "verbose": -9, "CMA_diagonal": False}
        # pycma works in two dimensions and more: a one-parameter search carries a dummy one
        self.pad = dim < 2
        self.es = cma.CMAEvolutionStrategy([0.5] * max(dim, 2), 0.3, opts)
        self._asked: list[NDArray[np.float64]] = []

    def replay(self, history: Sequence[tuple[int, NDArray[np.float64], float]]) -> None:
        batches: dict[int, list[tuple[NDArray[np.float64], float]]] = {}
        for b, x, v in history:
            batches.setdefault(b, []).append((x, v))
        for b in sorted(batches):
            runs = batches[b]
            if len(runs) == self.es.popsize:  # a whole generation; a partial one is lost
                self.es.ask()
                self.tell([x for x, _ in runs], [v for _, v in runs])

    def ask(self, numbers: Sequence[int],
            history: Sequence[tuple[int, NDArray[np.float64], float]]) -> list[NDArray[np.float64]]:
        xs = [np.asarray(x, dtype=np.float64) for x in self.es.ask()]
        self._asked = xs
        pts = [x[:1] if self.pad else x for x in xs]
        return pts[:len(numbers)]

    def tell(self, points: Sequence[NDArray[np.float64]], values: Sequence[float]) -> None:
        if len(points) != self.es.popsize:
            return  # not a whole generation (the budget's last, short batch)
        finite = [v for v in values if math.isfinite(v)]
        worst = (max(finite) + 1.0) if finite else 1.0
        xs = [np.append(p, 0.5) if self.pad else np.asarray(p) for p in points]
        self.es.tell(xs, [v if math.isfinite(v) else worst for v in values])


def method(name: str, dim: int, seed: int, batch: int) -> Method:
    """The method ``name`` (``tpe`` is Optuna's own sampler and has no :class:`Method`)."""
    classes: dict[str, type[Method]] = {"random": Random, "cem": CEM, "cmaes": CMAES}
    return classes[name](dim, seed, batch)
