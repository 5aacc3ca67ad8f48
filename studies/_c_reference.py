"""A hand-written C version of the benchmarked closed loop: the speed a user could get without JAX.

The 000 cart-rod (no friction) under state feedback ``u = sat(-K x)``, RK4,
the batch split over OpenMP threads, each thread stepping its part of the
batch as structure-of-arrays so that GCC vectorises the inner loop over the
batch and calls glibc's vector math (libmvec) for sin, cos, exp, log1p and
tanh (``-O3 -march=native -ffast-math -fopenmp``). Saturation kinds: the hard
clip, pendjax's tanh-knee saturation and its softplus clip in the same
rearranged form as :func:`pendjax.actuators.saturate_softplus`. Built on
demand with the system's C compiler; :func:`available` says whether one is
there (nothing else needs it).
"""

from __future__ import annotations

import shutil
import subprocess
import tempfile
from collections.abc import Sequence
from pathlib import Path

SOURCE = r"""
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <time.h>
#include <omp.h>

typedef REAL real;

static double now(void) { struct timespec t; clock_gettime(CLOCK_MONOTONIC, &t); return t.tv_sec + 1e-9 * t.tv_nsec; }

static inline real sat(real u, real u_max, real k) {
#if KIND == 0
    return fmin(fmax(u, -u_max), u_max);
#elif KIND == 1  /* tanh knee: identity to core, tanh bend beyond */
    real r = fabs(u), w = u_max / k, core = u_max - w;
    return copysign(r > core ? core + w * tanh((r - core) / w) : r, u);
#else  /* softplus clip */
    real r = fabs(u), beta = k / u_max;
    real e1 = exp(-beta * fabs(r - u_max)), e2 = exp(-beta * (r + u_max));
    return copysign(fmin(r, u_max) + log1p((e2 - e1) / (1 + e1)) / beta, u);
#endif
}

/* The cart-rod's accelerations (a: cart, al: rod) as a macro: out-parameters would be addressable locals,
   which GCC does not vectorise. */
#define RHS(th, w, u, a, al) do { \
    const real M_ = 0.0027, m_ = 0.0378, l_ = 0.07, J_ = 0.0378 * 0.14 * 0.14 / 12, g_ = 9.81; \
    const real ml = m_ * l_, Jp = J_ + m_ * l_ * l_, mt = M_ + m_; \
    real sn = sin(th), cs = cos(th); \
    real r1 = (u) + ml * sn * (w) * (w), r2 = ml * g_ * sn; \
    real det = mt * Jp - (ml * cs) * (ml * cs); \
    a = (Jp * r1 - ml * cs * r2) / det; \
    al = (mt * r2 - ml * cs * r1) / det; \
} while (0)

int main(int argc, char **argv) {
    if (argc < 6) { fprintf(stderr, "usage: batch steps repeats u_max sharpness\n"); return 2; }
    int B = atoi(argv[1]), steps = atoi(argv[2]), repeats = atoi(argv[3]);
    const real u_max = atof(argv[4]), k = atof(argv[5]), dt = 1e-3, h = dt / 2;
    const real K0 = K_0, K1 = K_1, K2 = K_2, K3 = K_3;
    real *p = malloc(sizeof(real) * B), *th = malloc(sizeof(real) * B);
    real *v = malloc(sizeof(real) * B), *w = malloc(sizeof(real) * B);
    double times[64]; int nt = 0;
    for (int rep = 0; rep < repeats + 1; rep++) {
        for (int i = 0; i < B; i++) { p[i] = 0; th[i] = -0.3 + 0.6 * (i + 0.5) / B; v[i] = 0; w[i] = 0; }
        double t0 = now();
        #pragma omp parallel
        {
            int n = omp_get_num_threads(), id = omp_get_thread_num();
            int lo = (int)((long)B * id / n), hi = (int)((long)B * (id + 1) / n);
            real *restrict P = p, *restrict TH = th, *restrict V = v, *restrict W = w;
            for (int s = 0; s < steps; s++) {
                #pragma omp simd
                for (int i = lo; i < hi; i++) {
                    real x0 = P[i], x1 = TH[i], x2 = V[i], x3 = W[i], a1, b1, a2, b2, a3, b3, a4, b4;
                    RHS(x1, x3, sat(-(K0 * x0 + K1 * x1 + K2 * x2 + K3 * x3), u_max, k), a1, b1);
                    real y0 = x0 + h * x2, y1 = x1 + h * x3, y2 = x2 + h * a1, y3 = x3 + h * b1;
                    RHS(y1, y3, sat(-(K0 * y0 + K1 * y1 + K2 * y2 + K3 * y3), u_max, k), a2, b2);
                    real z0 = x0 + h * y2, z1 = x1 + h * y3, z2 = x2 + h * a2, z3 = x3 + h * b2;
                    RHS(z1, z3, sat(-(K0 * z0 + K1 * z1 + K2 * z2 + K3 * z3), u_max, k), a3, b3);
                    real q0 = x0 + dt * z2, q1 = x1 + dt * z3, q2 = x2 + dt * a3, q3 = x3 + dt * b3;
                    RHS(q1, q3, sat(-(K0 * q0 + K1 * q1 + K2 * q2 + K3 * q3), u_max, k), a4, b4);
                    P[i] = x0 + dt / 6 * (x2 + 2 * y2 + 2 * z2 + q2);
                    TH[i] = x1 + dt / 6 * (x3 + 2 * y3 + 2 * z3 + q3);
                    V[i] = x2 + dt / 6 * (a1 + 2 * a2 + 2 * a3 + a4);
                    W[i] = x3 + dt / 6 * (b1 + 2 * b2 + 2 * b3 + b4);
                }
            }
        }
        if (rep > 0 && nt < 64) times[nt++] = now() - t0;  /* the first run warms caches and threads */
    }
    for (int i = 0; i < nt; i++)
        for (int j = i + 1; j < nt; j++)
            if (times[j] < times[i]) { double c = times[i]; times[i] = times[j]; times[j] = c; }
    double checksum = 0; for (int i = 0; i < B; i++) checksum += p[i] + th[i] + v[i] + w[i];
    printf("%.9f %.17g\n", times[nt / 2], checksum);
    return 0;
}
"""


def available() -> bool:
    """Whether a C compiler (``cc``) is on the PATH."""
    return shutil.which("cc") is not None


KIND_CODES = {"hard": 0, "tanh": 1, "softplus": 2}


def build(K: Sequence[float], dtype: str, kind: str, folder: Path | None = None) -> Path:
    """Compile the reference for gain ``K`` (4,), ``dtype`` ("float64"/"float32") and saturation ``kind``."""
    real = {"float64": "double", "float32": "float"}[dtype]
    folder = Path(folder or tempfile.mkdtemp(prefix="pendjax_c_"))
    src = folder / "rollout.c"
    src.write_text(SOURCE)
    exe = folder / f"rollout_{dtype}_{kind}"
    defines = [f"-DREAL={real}", f"-DKIND={KIND_CODES[kind]}"] + [f"-DK_{i}={float(k)!r}" for i, k in enumerate(K)]
    subprocess.run(
        ["cc", "-O3", "-march=native", "-ffast-math", "-fopenmp", *defines, str(src), "-o", str(exe), "-lm"],
        check=True,
        capture_output=True,
        text=True,
    )
    return exe


def run(
    exe: Path, batch: int, steps: int, repeats: int, u_max: float, sharpness: float, threads: int
) -> tuple[float, float]:
    """Median seconds of ``repeats`` runs (after one warm-up) and a checksum of the final states."""
    import os

    env = dict(os.environ, OMP_NUM_THREADS=str(threads))
    out = subprocess.run(
        [str(exe), str(batch), str(steps), str(repeats), repr(u_max), repr(sharpness)],
        check=True,
        capture_output=True,
        text=True,
        env=env,
    ).stdout.split()
    return float(out[0]), float(out[1])
