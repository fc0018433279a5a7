"""The aberration-conditioned CNN-Transformer (paper Sections 2.3-2.4): model, size, data, training,
checkpoints and inference. Importing this package imports torch; the CLI modules import it lazily."""
from estimator.net.model import AberrationConditionedNet, NetConfig, Normalisation
from estimator.net.predict import NetPredictor
from estimator.net.size import ModelSize, count_flops, count_parameters, model_size

__all__ = [
    "AberrationConditionedNet",
    "ModelSize",
    "NetConfig",
    "NetPredictor",
    "Normalisation",
    "count_flops",
    "count_parameters",
    "model_size",
]
