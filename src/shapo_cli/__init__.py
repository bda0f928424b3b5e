"""shapo: ShAPO (ECCV 2022) on a CPU — textured meshes, 6D pose and metric size from one RGB-D capture."""

from shapo_cli.categories import CATEGORIES, CLASS_IDS, SYMMETRIC_CATEGORIES

__version__ = "0.1.0"
__all__ = ["CATEGORIES", "CLASS_IDS", "SYMMETRIC_CATEGORIES", "__version__"]
