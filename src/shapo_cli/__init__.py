"""shapo: ShAPO (ECCV 2022) on a CPU — textured meshes, 6D pose and metric size from one RGB-D capture."""

from shapo_cli.categories import CATEGORIES, CLASS_IDS, SYMMETRIC_CATEGORIES

__version__ = "0.1.0"
__all__ = ["CATEGORIES", "CLASS_IDS", "SYMMETRIC_CATEGORIES", "Shapo", "__version__"]


def __getattr__(name: str):
    """``shapo_cli.Shapo`` (the engine) is imported on first use, so importing the package stays light."""
    if name == "Shapo":
        from shapo_cli.infer.engine import Shapo

        return Shapo
    raise AttributeError(f"module 'shapo_cli' has no attribute {name!r}")
