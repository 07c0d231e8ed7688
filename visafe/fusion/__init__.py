"""Multi-view fusion: image tracks from several cameras -> 3D intruder tracks -> CBF estimate.

In the manner of Stone Soup, one module per role behind a small base class, composed by
:class:`~visafe.fusion.tracker.MultiViewTracker`: unprojection (``Unprojector``), predictor
(``Predictor``), updater (``Updater``), associator (``Associator``), initiator
(``Initiator``), deleter (``Deleter``).
"""

from visafe.fusion.associator import AngularGatingAssociator, Associator
from visafe.fusion.deleter import (
    CompositeDeleter,
    CovarianceDeleter,
    Deleter,
    DuplicateDeleter,
    UpdateTimeDeleter,
)
from visafe.fusion.initiator import Initiator, MOfNInitiator
from visafe.fusion.predictor import (
    AnglePredictor,
    ConstantVelocityPredictor,
    Predictor,
    RangePredictor,
)
from visafe.fusion.states import (
    FusionError,
    FusionNoise,
    GaussianState,
    Hypothesis,
    LosMeasurement,
    Track,
)
from visafe.fusion.tracker import MultiViewTracker, horizontal_estimate
from visafe.fusion.unprojection import PinholeUnprojector, Unprojector
from visafe.fusion.updater import AngleUpdater, LogRangeUpdater, Updater

__all__ = [
    "AnglePredictor",
    "AngleUpdater",
    "AngularGatingAssociator",
    "Associator",
    "CompositeDeleter",
    "ConstantVelocityPredictor",
    "CovarianceDeleter",
    "Deleter",
    "DuplicateDeleter",
    "FusionError",
    "FusionNoise",
    "GaussianState",
    "Hypothesis",
    "Initiator",
    "LogRangeUpdater",
    "LosMeasurement",
    "MOfNInitiator",
    "MultiViewTracker",
    "PinholeUnprojector",
    "Predictor",
    "RangePredictor",
    "Track",
    "Unprojector",
    "Updater",
    "UpdateTimeDeleter",
    "horizontal_estimate",
]
