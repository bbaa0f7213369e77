"""Is the smoother's criterion honest across neighborhood sizes? A noisy plane says.

On a plane every local fit of planes (``degree=1`` at the largest rho:
the least-squares plane) is unbiased, so a larger neighborhood is always
better, and an honest estimate of the prediction error must fall with the
size. For each ``k`` of ``--ks``, ``LocalTPSSmoother(blend=True, degree=1,
rhos=[1e4], n_select=None)`` with ``n_passes`` 1 and 2 prints:

- ``score``: its blended leave-one-out criterion (the last pass's), over
  ``E|n|`` (the mean absolute normal noise, ``sqrt(2 / pi) sigma``);
- ``held-out``: 10% of the points left out of everything, the smoother
  (``0.9 k`` neighbors) fitted to the rest, the held-out points' mean
  distance to the blended surface along the plane's normal (``ref``) and
  along the fits' common direction (``common``), over ``E|n|``;
- ``ratio``: the surface-distance ratio (ground truth) of the inner points
  (8 h away from the square's edges).

Run: ``nice -n 10 python benchmarks/exp_surface_criterion_bias.py --points
3000 --noise 2 --ks 15,30,50,100``.
"""

import argparse

import numpy as np

from skrbf._core._spacing import mean_nn_distance
from skrbf.surface import LocalTPSSmoother
from skrbf.surface._held_out import HELD_OUT_FRACTION, held_out_error, held_out_split


def noisy_plane(n, noise, seed=0):
    """``(clean, noisy, inner, h)``: ``n`` uniform points on a square, noise in units of h."""
    rng = np.random.default_rng(seed)
    side = np.sqrt(n)
    clean = np.column_stack([rng.uniform(0, side, (n, 2)), np.zeros(n)])
    h = mean_nn_distance(clean)
    noisy = clean + rng.normal(scale=noise * h, size=clean.shape)
    inner = (np.abs(clean[:, :2] - side / 2) < side / 2 - 8 * h).all(axis=1)
    return clean, noisy, inner, h


def _smoother(k, passes):
    return LocalTPSSmoother(
        n_neighbors=k,
        blend=True,
        degree=1,
        rhos=[1e4],
        n_passes=passes,
        n_select=None,
        random_state=0,
    )


def run(n, noise, ks, out=print):
    _, noisy, inner, h = noisy_plane(n, noise)
    mean_noise = np.sqrt(2 / np.pi) * noise * h
    held = held_out_split(n, HELD_OUT_FRACTION, 0)
    normal = np.tile([0.0, 0.0, 1.0], (int(held.sum()), 1))
    rows = []
    for k in ks:
        for passes in (1, 2):
            sm = _smoother(k, passes)
            z = sm.fit_transform(noisy)[:, 2]
            ratio = np.abs(z[inner]).mean() / np.abs(noisy[inner, 2]).mean()
            score = sm.pass_scores_[-1] / mean_noise
            sub = _smoother(max(4, round(k * (1 - HELD_OUT_FRACTION))), passes)
            sub.fit(noisy[~held])
            ref = held_out_error(sub, noisy[held], normal) / mean_noise
            common = held_out_error(sub, noisy[held]) / mean_noise
            rows.append((k, passes, score, ref, common, ratio))
            out(
                f"k {k:4d}  passes {passes}  score {score:.4f}  held-out ref {ref:.4f}  "
                f"common {common:.4f}  ratio {ratio:.3f}",
                flush=True,
            )
    return rows


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--points", type=int, default=3000)
    parser.add_argument("--noise", type=float, default=2.0, help="in units of h")
    parser.add_argument("--ks", default="15,30,50,100")
    args = parser.parse_args(argv)
    print(f"noisy plane: {args.points} points, noise {args.noise:g} h per coordinate")
    print("(score, held-out: over E|n|; ratio: surface distance, smoothed / noisy, inner points)")
    run(args.points, args.noise, [int(k) for k in args.ks.split(",")])


if __name__ == "__main__":
    main()
