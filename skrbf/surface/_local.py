"""Local thin plate spline smoothing of 3-D point clouds."""

import time
from numbers import Integral

import numpy as np
from scipy.spatial import cKDTree
from sklearn.base import BaseEstimator, TransformerMixin, _fit_context, clone
from sklearn.utils import check_array, check_random_state
from sklearn.utils._param_validation import Interval, StrOptions
from sklearn.utils.validation import check_is_fitted

from .._core._bootstrap import draw_bootstrap
from .._core._kernel import polynomial_matrix, polynomial_powers, tps_from_sqdist
from .._core._multi import make_problem, many_path_errors, stacked_fits
from ._frames import local_frames, neighbourhoods, orient_normals, to_local, to_world

__all__ = ["LocalTPSSmoother"]

#: ``n_iter="auto"`` refines the frames once when the estimated noise standard
#: deviation exceeds this many mean nearest-neighbour distances.
_AUTO_NOISE_TO_SPACING = 0.75

#: Default rho grid, in units of the neighbourhood radius squared.
DEFAULT_RHOS = np.concatenate([[0.0], np.geomspace(1e-3, 1e4, 22)])
_CRITERIA = {"bootstrap_loo": "bootstrap_loo_error", "loo": "loo_error", "gcv": "gcv"}


def _distinct_points(X):
    """Distinct rows of ``X`` in order of first occurrence.

    Returns ``(Xd, row_of, first)``: ``Xd = X[first]`` and ``X == Xd[row_of]``
    row by row. Without duplicates ``Xd`` is ``X`` and both maps are the
    identity.
    """
    n = X.shape[0]
    _, first, inverse = np.unique(X, axis=0, return_index=True, return_inverse=True)
    if first.size == n:
        return X, np.arange(n), np.arange(n)
    order = np.argsort(first)
    rank = np.empty_like(order)
    rank[order] = np.arange(order.size)
    return X[first[order]], rank[inverse.reshape(-1)], first[order]


def _check_surface(local, idx):
    """Raise ``ValueError`` if some neighbourhood spans no surface (collinear)."""
    uv = local[:, :, :2] - local[:, :, :2].mean(axis=1, keepdims=True)
    ev = np.linalg.eigvalsh(np.einsum("nki,nkj->nij", uv, uv))  # ascending
    flat = ev[:, 0] <= 1e-20 * ev[:, 1]  # singular values 1e-10 apart
    if np.any(flat):
        i = int(np.flatnonzero(flat)[0])
        raise ValueError(
            f"{int(flat.sum())} of {flat.size} neighborhoods (the first around distinct "
            f"point {int(idx[i, 0])}) are collinear: their points lie on a line, so no "
            "surface passes through them; use a larger n_neighbors or a cloud that "
            "samples a surface."
        )


def _self_first(idx):
    """Make every point the first member of its own neighbourhood.

    With duplicate points the tree may list a twin first; swap it so that
    column 0 is the point itself.
    """
    n = idx.shape[0]
    rows = np.flatnonzero(idx[:, 0] != np.arange(n))
    for i in rows:
        pos = np.flatnonzero(idx[i] == i)
        j = pos[0] if pos.size else idx.shape[1] - 1
        idx[i, j] = idx[i, 0]
        idx[i, 0] = i
    return idx


class LocalTPSSmoother(TransformerMixin, BaseEstimator):
    """Smooth a 3-D point cloud with local thin plate spline height fields.

    For every point: its ``n_neighbors`` nearest neighbours (scipy's
    ``cKDTree``), a local frame from PCA (the normal is the least-variance
    direction, oriented consistently over the cloud), heights ``w`` over
    the tangent plane, a thin plate spline height field ``w = s(u, v)``
    (coordinates divided by the neighbourhood radius, so that one rho means
    the same smoothing everywhere) with the smoothing parameter and the
    polynomial degree chosen by ``criterion``, and the point projected onto
    its fit along the normal.

    Selection is ``"pooled"`` (one ``(degree, rho)`` for the whole cloud,
    the one with the smallest mean criterion over ``n_select`` randomly
    chosen neighbourhoods: the paper's study averages its errors over points
    the same way) or ``"local"`` (each neighbourhood its own). The bootstrap
    fits of all neighbourhoods go through the batched small-system engine
    of :class:`~skrbf.ThinPlateSplineCV`, in chunks of bounded memory.

    Exact duplicate points are merged: the distinct points are smoothed
    and every row gets the result of its point, so :meth:`fit_transform`
    returns one row per input row.

    Read more in the :ref:`User Guide <surface>`.

    Parameters
    ----------
    n_neighbors : int, default=50
        Neighbourhood size ``k`` (the paper's 50), at least 4.
    rhos : array-like of float or None, default=None
        Candidate smoothing parameters, in units of the squared
        neighbourhood radius; ``None`` means 0 and 22 values from 1e-3 to
        1e4 (log-spaced). Large rho tends to the least-squares polynomial
        (plane or quadric: "jet" fitting).
    degree : {1, 2, "auto", "average"}, default="auto"
        Polynomial degree of the local fits; ``"auto"`` lets the criterion
        choose between 1 and 2 (degree 2 needs ``n_neighbors >= 15``);
        ``"average"`` smooths with degree 1 and with degree 2 (each with its
        own chosen rho and passes) and returns the mean of the two, a model
        average that is never far from the better of the two. On the whole
        noisy bunny (``benchmarks/bench_surface.py``) ``"average"`` gave
        0.451 / 0.366 / 0.338 / 0.293 at noise 0.25 / 0.5 / 1 / 2 h (below
        CGAL's jet smoothing, 0.483 / 0.375 / 0.343 / 0.331, at every level)
        and ``"auto"`` 0.450 / 0.376 / 0.326 / 0.259 (better at high noise,
        level with jet at 0.5 h). After an ``"average"`` fit, ``rho_`` is a
        dict ``{1: rho, 2: rho}``, ``degree_`` is ``"average"`` and
        ``estimators_`` holds the two fitted smoothers.
    selection : {"pooled", "local"}, default="pooled"
        One choice for the cloud or one per neighbourhood.
    criterion : {"bootstrap_loo", "loo", "gcv"}, default="loo"
        Eq. 7 (bootstrap leave-one-out), exact leave-one-out or GCV. On the
        whole noisy bunny (``benchmarks/bench_surface.py``) the pooled exact
        leave-one-out choice gave surface-distance ratios of 0.450 / 0.376 /
        0.326 / 0.259 at noise 0.25 / 0.5 / 1 / 2 h against 0.457 / 0.402 /
        0.336 / 0.259 for Eq. 7, at half the time (no bootstrap fits), so it
        is the default here.
    n_bootstraps : int, default=50
        Bootstrap sets per neighbourhood (the paper's ``B``).
    n_select : int or None, default=1000
        Neighbourhoods sampled for the pooled choice (``None``: all).
    n_iter : int or "auto", default="auto"
        Passes. Each pass after the first rebuilds the neighbourhoods and
        frames on the previous pass's smoothed cloud (better normals) and
        fits the *original* points again in them (so noise is not smoothed
        twice). ``"auto"`` makes a second pass when the noise standard
        deviation estimated from the first pass's criterion exceeds 0.75
        mean nearest-neighbour distances: PCA normals degrade when the
        noise is comparable to the point spacing, and on the bunny a second
        pass helps from there on and costs a little below (see
        ``benchmarks/bench_surface.py``).
    scale_rho_by_size : bool, default=True
        Fit bootstrap sets with ``rho * n_b / k`` (see
        :class:`~skrbf.ThinPlateSplineCV`).
    store_curves : bool, default=False
        Keep the per-point criterion curves of ``"local"`` selection in
        ``curves_``.
    chunk_size : int, default=2000
        Neighbourhoods per batch.
    n_jobs : int, default=None
        joblib workers for the bootstrap fits (``None``: threads over the
        cores). Results do not depend on it.
    random_state : int, RandomState instance or None, default=None
        Seeds the neighbourhood sample and the bootstrap draws.
    verbose : int, default=0
        Progress messages when > 0.

    Attributes
    ----------
    smoothed_points_ : ndarray of shape (n_points, 3)
        The result of the last pass (what :meth:`fit_transform` returns).
    normals_ : ndarray of shape (n_points, 3)
        Unit normals of the last pass's frames, consistently oriented.
    rho_ : float or ndarray of shape (n_points,)
        The chosen rho (pooled: one value; local: per point).
    degree_ : int or ndarray of shape (n_points,)
        The chosen degree.
    rhos_ : ndarray
        The candidate grid.
    selection_curves_ : dict
        Pooled mode: ``{degree: mean criterion over the sampled
        neighbourhoods along rhos_}`` for the last pass; also
        ``training_error`` curves under ``("training_error", degree)``.
    curves_ : ndarray of shape (n_points, n_degrees, n_rhos)
        Local mode with ``store_curves``: each point's criterion curves.
    neighbors_ : ndarray of shape (n_points, n_neighbors)
        Neighbourhoods of the kept pass (each point first), as row indices
        of the fitted points; a repeated point is represented by its first
        occurrence.
    pass_scores_ : list of float
        The pooled criterion of each pass (world units; lower is better).
    n_passes_ : int
        Number of passes made.
    noise_estimate_ : float
        With ``n_iter="auto"``: the noise standard deviation estimated from
        the first pass.

    See Also
    --------
    skrbf.ThinPlateSplineCV : one surface z = f(x, y), all criteria.

    Examples
    --------
    >>> import numpy as np
    >>> from skrbf.surface import LocalTPSSmoother
    >>> rng = np.random.default_rng(0)
    >>> uv = rng.uniform(-1, 1, size=(400, 2))
    >>> clean = np.column_stack([uv, 0.3 * np.sin(2 * uv[:, 0])])
    >>> noisy = clean + rng.normal(scale=0.02, size=clean.shape)
    >>> smoother = LocalTPSSmoother(n_neighbors=30, n_bootstraps=10, n_select=100,
    ...                             random_state=0)
    >>> smoothed = smoother.fit_transform(noisy)
    >>> bool(np.abs(smoothed - clean)[:, 2].mean() < np.abs(noisy - clean)[:, 2].mean())
    True
    """

    _parameter_constraints: dict = {
        "n_neighbors": [Interval(Integral, 4, None, closed="left")],
        "rhos": [None, "array-like"],
        "degree": [StrOptions({"auto", "average"}), Interval(Integral, 1, 2, closed="both")],
        "selection": [StrOptions({"pooled", "local"})],
        "criterion": [StrOptions(set(_CRITERIA))],
        "n_bootstraps": [Interval(Integral, 1, None, closed="left")],
        "n_select": [None, Interval(Integral, 1, None, closed="left")],
        "n_iter": [StrOptions({"auto"}), Interval(Integral, 1, None, closed="left")],
        "scale_rho_by_size": ["boolean"],
        "store_curves": ["boolean"],
        "chunk_size": [Interval(Integral, 1, None, closed="left")],
        "n_jobs": [Integral, None],
        "random_state": ["random_state"],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        n_neighbors=50,
        rhos=None,
        *,
        degree="auto",
        selection="pooled",
        criterion="loo",
        n_bootstraps=50,
        n_select=1000,
        n_iter="auto",
        scale_rho_by_size=True,
        store_curves=False,
        chunk_size=2000,
        n_jobs=None,
        random_state=None,
        verbose=0,
    ):
        self.n_neighbors = n_neighbors
        self.rhos = rhos
        self.degree = degree
        self.selection = selection
        self.criterion = criterion
        self.n_bootstraps = n_bootstraps
        self.n_select = n_select
        self.n_iter = n_iter
        self.scale_rho_by_size = scale_rho_by_size
        self.store_curves = store_curves
        self.chunk_size = chunk_size
        self.n_jobs = n_jobs
        self.random_state = random_state
        self.verbose = verbose

    # ----------------------------------------------------------- validation
    def _check_points(self, points, *, fitting):
        X = check_array(points, dtype=np.float64, ensure_min_samples=1, input_name="points")
        if X.shape[1] != 3:
            raise ValueError(f"points must have shape (n_points, 3); got shape {X.shape}.")
        if fitting and X.shape[0] < self.n_neighbors:
            raise ValueError(
                f"n_neighbors={self.n_neighbors} needs at least that many points; got {X.shape[0]}."
            )
        return X

    def _check_distinct(self, X):
        """Distinct points of ``X`` (see :func:`_distinct_points`), enough of them."""
        Xd, row_of, first = _distinct_points(X)
        if Xd.shape[0] < self.n_neighbors:
            raise ValueError(
                f"n_neighbors={self.n_neighbors} needs at least that many distinct points; "
                f"got {Xd.shape[0]} distinct among {X.shape[0]} (exact duplicates are merged)."
                + (" All points are identical: they span no surface." if Xd.shape[0] == 1 else "")
            )
        return Xd, row_of, first

    def _degrees(self):
        if self.degree == "auto":
            return (1, 2) if self.n_neighbors >= 15 else (1,)
        if self.degree == 2 and self.n_neighbors < 10:
            raise ValueError(
                f"degree=2 needs n_neighbors >= 10 (a quadric has 6 coefficients and "
                f"bootstrap sets hold ~63% of the points); got {self.n_neighbors}."
            )
        return (int(self.degree),)

    def _grid(self):
        if self.rhos is None:
            return DEFAULT_RHOS.copy()
        rhos = np.asarray(self.rhos, dtype=float).reshape(-1)
        if rhos.size == 0 or not np.all(np.isfinite(rhos)) or np.any(rhos < 0):
            raise ValueError(f"rhos must be finite values >= 0; got {self.rhos!r}.")
        if self.criterion == "gcv" and not np.any(rhos > 0):
            raise ValueError(
                "criterion='gcv' is undefined at rho = 0 (the fit interpolates, so GCV's "
                f"denominator vanishes): rhos must contain a positive value; got {self.rhos!r}."
            )
        return rhos

    def _log(self, msg):
        if self.verbose > 0:
            print(f"[LocalTPSSmoother] {msg}", flush=True)

    # ------------------------------------------------------------- criteria
    def _curves(self, local, degree, rhos, rng):
        """Criterion curves ``(P, R)`` of the neighbourhoods in ``local``."""
        column = _CRITERIA[self.criterion]
        out = []
        for start in range(0, local.shape[0], self.chunk_size):
            chunk = local[start : start + self.chunk_size]
            problems, scales = [], []
            for L in chunk:
                data, scale = make_problem(L[:, :2], L[:, 2], degree)
                problems.append(data)
                scales.append(scale)
            rho_n = rhos[None, :] / np.square(scales)[:, None]
            splits = None
            if self.criterion == "bootstrap_loo":
                splits = [draw_bootstrap(L.shape[0], self.n_bootstraps, rng) for L in chunk]
            res = many_path_errors(
                problems,
                rho_n,
                splits=splits,
                size_scaling=self.scale_rho_by_size,
                n_jobs=self.n_jobs,
            )
            out.append((res[column], res["training_error"]))
            self._log(f"criterion curves: {start + len(chunk)}/{local.shape[0]} neighbourhoods")
        return np.vstack([o[0] for o in out]), np.vstack([o[1] for o in out])

    def _select(self, local, radius, rhos, rng):
        """Choose (degree, rho); return per-point choices and the pass score.

        Criteria are compared in world units: each neighbourhood's error
        (computed in radius-scaled coordinates) is multiplied by its radius
        (squared for GCV), so that neighbourhoods count by their physical
        error and passes with different frames are comparable.
        """
        degrees = self._degrees()
        n = local.shape[0]
        power = 2 if self.criterion == "gcv" else 1
        if self.selection == "pooled":
            size = n if self.n_select is None else min(self.n_select, n)
            sample = np.sort(rng.choice(n, size=size, replace=False))
            scale = radius[sample, None] ** power
            curves = {}
            best = (np.inf, None, None)
            for deg in degrees:
                crit, train = self._curves(local[sample], deg, rhos, rng)
                scaled = crit * scale
                defined = ~np.isnan(scaled)
                # GCV is undefined at rho = 0: such columns stay NaN.
                with np.errstate(invalid="ignore", divide="ignore"):
                    mean = np.where(defined, scaled, 0.0).sum(axis=0) / defined.sum(axis=0)
                curves[deg] = mean
                curves[("training_error", deg)] = (train * radius[sample, None]).mean(axis=0)
                j = int(np.nanargmin(mean))
                if mean[j] < best[0]:
                    best = (float(mean[j]), deg, float(rhos[j]))
            self._log(f"pooled choice: degree {best[1]}, rho {best[2]:g}")
            choice = (np.full(n, best[2]), np.full(n, best[1], dtype=int), best[1], best[2])
            return choice, best[0], curves
        all_curves = np.stack([self._curves(local, deg, rhos, rng)[0] for deg in degrees], 1)
        all_curves = all_curves * radius[:, None, None] ** power
        filled = np.where(np.isnan(all_curves), np.inf, all_curves).reshape(n, -1)
        flat = np.argmin(filled, axis=1)
        deg_idx, rho_idx = np.divmod(flat, rhos.size)
        deg = np.asarray(degrees)[deg_idx]
        score = float(filled[np.arange(n), flat].mean())
        return (rhos[rho_idx], deg, deg, rhos[rho_idx]), score, all_curves

    def _noise_estimate(self, score):
        """Noise standard deviation along the normals implied by a pass score.

        The chosen fit's prediction error is dominated by the noise: for
        Gaussian noise of standard deviation sigma the mean absolute error is
        ``sigma * sqrt(2 / pi)`` (squared error: ``sigma**2``).
        """
        if self.criterion == "gcv":
            return float(np.sqrt(max(score, 0.0)))
        return float(score * np.sqrt(np.pi / 2))

    def _fit_pass(self, X, frame_points, rhos, rng):
        """One pass: neighbourhoods and frames from ``frame_points``, fits of ``X``."""
        idx = _self_first(neighbourhoods(frame_points, self.n_neighbors)[0])
        origin, basis, radius = local_frames(frame_points, idx)
        flip = orient_normals(frame_points, basis[:, 2], idx)
        basis[flip, 1:] *= -1  # flip normal and e2: the frame stays right-handed
        local = to_local(X, idx, origin, basis, radius)
        _check_surface(local, idx)
        (rho_pp, deg_pp, degree, rho), score, curves = self._select(local, radius, rhos, rng)
        coef = np.zeros(idx.shape)
        poly = np.zeros((idx.shape[0], 6))
        w_fit = np.empty(idx.shape[0])
        for deg in np.unique(deg_pp):
            sel = np.flatnonzero(deg_pp == deg)
            for start in range(0, sel.size, self.chunk_size):
                part = sel[start : start + self.chunk_size]
                L = local[part]
                fitted, lam, a = stacked_fits(L[:, :, :2], L[:, :, 2], rho_pp[part], int(deg))
                w_fit[part] = fitted[:, 0]
                coef[part] = lam
                poly[part, : a.shape[1]] = a
        centre = local[:, 0, :].copy()
        centre[:, 2] = w_fit
        smoothed = to_world(centre[:, None, :], origin, basis, radius)[:, 0, :]
        return {
            "smoothed": smoothed,
            "score": score,
            "curves": curves,
            "rho": rho,
            "degree": degree,
            "deg_pp": deg_pp,
            "idx": idx,
            "frames": (origin, basis, radius),
            "local": local,
            "coef": coef,
            "poly": poly,
            "frame_points": frame_points,
        }

    # ------------------------------------------------------------------ fit
    @_fit_context(prefer_skip_nested_validation=True)
    def fit(self, points, y=None):
        """Smooth the cloud; the result is in ``smoothed_points_``.

        Parameters
        ----------
        points : array-like of shape (n_points, 3)
            The point cloud.
        y : None
            Ignored.

        Returns
        -------
        self : LocalTPSSmoother
            The fitted smoother.

        Raises
        ------
        ValueError
            For points of the wrong shape, with NaN or infinity, or fewer
            than ``n_neighbors`` distinct ones; for a neighborhood whose
            points are collinear (no surface); for ``degree=2`` with fewer
            than 10 neighbours; for negative rhos, and for
            ``criterion="gcv"`` without a positive rho.
        """
        X = self._check_points(points, fitting=True)
        if self.degree == "average":
            return self._fit_average(X)
        rhos = self._grid()
        X_all = X
        X, row_of, first = self._check_distinct(X_all)
        rng = check_random_state(self.random_state)
        t0 = time.perf_counter()
        auto = self.n_iter == "auto"
        passes = 2 if auto else int(self.n_iter)
        frame_points = X
        self.pass_scores_ = []
        for it in range(passes):
            result = self._fit_pass(X, frame_points, rhos, rng)
            self.pass_scores_.append(result["score"])
            self._log(
                f"pass {it + 1}: degree {result['degree']}, rho {result['rho']}, "
                f"criterion {result['score']:.4g} ({time.perf_counter() - t0:.1f} s)"
            )
            best = result
            self.n_passes_ = it + 1
            if auto and it == 0:
                self.noise_estimate_ = self._noise_estimate(result["score"])
                spacing = float(np.mean(cKDTree(X).query(X, k=2)[0][:, 1]))
                if self.noise_estimate_ <= _AUTO_NOISE_TO_SPACING * spacing:
                    break  # PCA frames are reliable at this noise: one pass
            frame_points = result["smoothed"]
        self.rhos_ = rhos
        self.smoothed_points_ = best["smoothed"][row_of]
        self.rho_ = best["rho"] if self.selection == "pooled" else best["rho"][row_of]
        self.degree_ = best["degree"] if self.selection == "pooled" else best["degree"][row_of]
        if self.selection == "pooled":
            self.selection_curves_ = best["curves"]
        elif self.store_curves:
            self.curves_ = best["curves"][row_of]
        self.normals_ = best["frames"][1][row_of, 2]
        self.neighbors_ = first[best["idx"]][row_of]
        self._idx = best["idx"]
        self._row_of = row_of
        self._frames = best["frames"]
        self._local = best["local"]
        self._coef = best["coef"]
        self._poly = best["poly"]
        self._deg = best["deg_pp"]
        self._pass_points = best["frame_points"]
        self._data_points = X
        self.n_features_in_ = 3
        return self

    def _fit_average(self, X):
        """``degree="average"``: the mean of the degree-1 and degree-2 smoothings."""
        if self.n_neighbors < 15:
            raise ValueError(
                f"degree='average' needs n_neighbors >= 15 for its degree-2 fits; got "
                f"{self.n_neighbors}."
            )
        subs = [clone(self).set_params(degree=d).fit(X) for d in (1, 2)]
        self.estimators_ = subs
        self.smoothed_points_ = 0.5 * (subs[0].smoothed_points_ + subs[1].smoothed_points_)
        normals = subs[0].normals_ + subs[1].normals_
        self.normals_ = normals / np.linalg.norm(normals, axis=1, keepdims=True)
        self.rho_ = {1: subs[0].rho_, 2: subs[1].rho_}
        self.degree_ = "average"
        self.rhos_ = subs[0].rhos_
        self.neighbors_ = subs[0].neighbors_
        self.pass_scores_ = [s.pass_scores_ for s in subs]
        self.n_passes_ = max(s.n_passes_ for s in subs)
        self.n_features_in_ = 3
        return self

    def fit_transform(self, points, y=None):
        """Smooth the cloud and return the smoothed points.

        Parameters
        ----------
        points : array-like of shape (n_points, 3)
            The point cloud.
        y : None
            Ignored.

        Returns
        -------
        ndarray of shape (n_points, 3)
            ``smoothed_points_``.
        """
        return self.fit(points).smoothed_points_

    # ------------------------------------------------------------ evaluate
    def _height(self, i, uv):
        """Local height fields ``s_i(u, v)``: ``i`` (q,), ``uv`` (q, g, 2) -> (q, g)."""
        centres = self._local[i, :, :2]  # (q, k, 2)
        diff = uv[:, :, None, :] - centres[:, None, :, :]
        phi = tps_from_sqdist((diff**2).sum(axis=-1))
        w = np.einsum("qgk,qk->qg", phi, self._coef[i])
        for deg in np.unique(self._deg[i]):
            rows = self._deg[i] == deg
            P = polynomial_matrix(uv[rows], polynomial_powers(2, int(deg)))
            w[rows] += np.einsum("qgm,qm->qg", P, self._poly[i][rows][:, : P.shape[-1]])
        return w

    def transform(self, points):
        """Project points onto the fitted local surfaces.

        Each point is expressed in the frame of its nearest point of the
        (last pass's) cloud and moved along that frame's normal onto its
        height field.

        Parameters
        ----------
        points : array-like of shape (n_queries, 3)
            Points near the surface.

        Returns
        -------
        ndarray of shape (n_queries, 3)
            The projected points.
        """
        check_is_fitted(self, "smoothed_points_")
        if isinstance(self.degree_, str):  # degree="average"
            return 0.5 * sum(s.transform(points) for s in self.estimators_)
        X = self._check_points(points, fitting=False)
        _, nearest = cKDTree(self._pass_points).query(X)
        origin, basis, radius = (a[nearest] for a in self._frames)
        out = np.empty_like(X)
        for start in range(0, X.shape[0], self.chunk_size):
            sl = slice(start, start + self.chunk_size)
            loc = np.einsum("nj,nij->ni", X[sl] - origin[sl], basis[sl]) / radius[sl, None]
            loc[:, 2] = self._height(nearest[sl], loc[:, None, :2])[:, 0]
            out[sl] = to_world(loc[:, None, :], origin[sl], basis[sl], radius[sl])[:, 0]
        return out

    def local_surface(self, index, grid_size=25):
        """The fitted height field of one neighbourhood on a grid, for plots.

        Parameters
        ----------
        index : int
            The point (a row of the fitted points, ``0 <= index < n_points``)
            whose neighbourhood to evaluate.
        grid_size : int, default=25
            Grid points per side (at least 2), over the neighbourhood's
            extent in its tangent plane.

        Returns
        -------
        dict
            ``"grid"``: world coordinates of shape ``(grid_size, grid_size,
            3)``; ``"local_grid"``: the same in the frame's ``(u, v, w)``
            (radius-scaled); ``"points"``: the neighbourhood's points
            ``(k, 3)`` (world) and ``"local_points"`` (frame).

        Raises
        ------
        TypeError
            If ``index`` or ``grid_size`` is not an integer.
        ValueError
            If ``index`` is out of range or ``grid_size < 2``.
        """
        check_is_fitted(self, "smoothed_points_")
        if isinstance(self.degree_, str):  # degree="average"
            parts = [s.local_surface(index, grid_size) for s in self.estimators_]
            out = dict(parts[0])
            out["grid"] = 0.5 * (parts[0]["grid"] + parts[1]["grid"])
            out["local_grid"] = 0.5 * (parts[0]["local_grid"] + parts[1]["local_grid"])
            return out
        n = self._row_of.size
        if isinstance(index, (bool, np.bool_)) or not isinstance(index, Integral):
            raise TypeError(f"index must be an integer point index; got {index!r}.")
        if not 0 <= index < n:
            raise ValueError(f"index must be in [0, {n}) (a row of the fitted points): {index}.")
        if isinstance(grid_size, (bool, np.bool_)) or not isinstance(grid_size, Integral):
            raise TypeError(f"grid_size must be an integer >= 2; got {grid_size!r}.")
        if grid_size < 2:
            raise ValueError(f"grid_size must be an integer >= 2; got {grid_size}.")
        i = int(self._row_of[index])
        L = self._local[i]
        u = np.linspace(L[:, 0].min(), L[:, 0].max(), grid_size)
        v = np.linspace(L[:, 1].min(), L[:, 1].max(), grid_size)
        U, V = np.meshgrid(u, v)
        uv = np.column_stack([U.ravel(), V.ravel()])
        W = self._height(np.array([i]), uv[None])[0].reshape(U.shape)
        local_grid = np.stack([U, V, W], axis=-1)
        origin, basis, radius = (a[i : i + 1] for a in self._frames)
        world = to_world(local_grid.reshape(1, -1, 3), origin, basis, radius)
        return {
            "grid": world.reshape(grid_size, grid_size, 3),
            "local_grid": local_grid,
            "points": self._data_points[self._idx[i]],
            "local_points": L,
        }

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.target_tags.required = False
        return tags
