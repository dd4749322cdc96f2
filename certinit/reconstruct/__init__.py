"""The reconstruction hook (``certinit reconstruct``): a certified initial pair for incremental mapping, certified
poses for global mapping.

The room's modules, by role: :mod:`certinit.reconstruct.run` the mapping run (:func:`reconstruct`,
:func:`seed_reconstruction`, :class:`ReconstructionResult`); :mod:`certinit.reconstruct.initial_pair` the
candidates, criteria and ranking (:func:`choose_initial_pair`); :mod:`certinit.reconstruct.pair_geometry` the
triangulation angles, the certificate's rotation region and the comparison of two relative poses. This package
re-exports the hook's public names.
"""

from .initial_pair import CHOOSER_SETTINGS, CandidatePair, InitialPairChoice, NoInitialPairError, choose_initial_pair
from .pair_geometry import (certificate_rotation_region, pose_difference_deg, relative_pose_in_model,
                            rotation_region, triangulation_angles)
from .run import (MODEL_FILES, PoseSources, ReconstructInputError, ReconstructionError, ReconstructionResult,
                  reconstruct, seed_reconstruction)

__all__ = [
    "CHOOSER_SETTINGS", "MODEL_FILES", "CandidatePair", "InitialPairChoice", "NoInitialPairError",
    "ReconstructionError", "ReconstructInputError", "PoseSources", "ReconstructionResult", "choose_initial_pair",
    "reconstruct", "seed_reconstruction", "triangulation_angles", "rotation_region", "certificate_rotation_region",
    "relative_pose_in_model", "pose_difference_deg",
]
