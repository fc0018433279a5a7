"""The synthetic spot data set of the paper's Section 2.2: configuration, generation, shards."""
from .config import SPLITS, DatasetConfig
from .generate import generate, make_samples, split_indices
from .shards import load_split

__all__ = ["DatasetConfig", "SPLITS", "generate", "make_samples", "split_indices", "load_split"]
