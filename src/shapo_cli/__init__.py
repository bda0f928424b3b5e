"""shapo: ShAPO (ECCV 2022) on a CPU — textured meshes, 6D pose and metric size from one RGB-D capture."""

import os as _os

# OpenMP's worker threads wait for work by sleeping rather than spinning (libgomp reads this once, when torch loads
# it; a value the user set stays). Measured on 2 AVX2 cores, the example frame with 2 threads: quiet, the same
# speed (3.7-3.8 s vs 3.5-4.2 s); beside another busy job, 11.0 s instead of 27.1 s (docs/benchmarks.md).
_os.environ.setdefault("OMP_WAIT_POLICY", "PASSIVE")

from shapo_cli.categories import CATEGORIES, CLASS_IDS, SYMMETRIC_CATEGORIES

__version__ = "0.1.0"
__all__ = ["CATEGORIES", "CLASS_IDS", "SYMMETRIC_CATEGORIES", "Shapo", "__version__"]


def __getattr__(name: str):
    """``shapo_cli.Shapo`` (the engine) is imported on first use, so importing the package stays light."""
    if name == "Shapo":
        from shapo_cli.infer.engine import Shapo

        return Shapo
    raise AttributeError(f"module 'shapo_cli' has no attribute {name!r}")
