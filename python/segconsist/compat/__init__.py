"""Drop-in replacements for the scoring functions people already call.

One submodule per origin, each with the original's signature and numbers, computed from
:func:`segconsist.overlap`'s contingency table:

=====================  ===============================================================
``compat.skimage``     ``contingency_table``, ``variation_of_information``,
                       ``adapted_rand_error`` (``skimage.metrics``)
``compat.sklearn``     ``contingency_matrix`` (``sklearn.metrics.cluster``)
``compat.stardist``    ``matching``, ``matching_dataset`` (``stardist.matching``)
``compat.cellpose``    ``average_precision``, ``mask_ious``,
                       ``aggregated_jaccard_index`` (``cellpose.metrics``)
``compat.davis``       ``db_eval_iou``, ``db_eval_boundary``, ``f_measure``,
                       ``db_statistics``, ``evaluate_semisupervised``,
                       ``evaluate_unsupervised``, ``evaluate_sequence``
                       (davis2017-evaluation, J and F, both protocols)
``compat.coco``        ``iou`` (``pycocotools.mask.iou`` on label images)
``compat.trackeval``   ``evaluate_mots``, ``evaluate_mots_benchmark`` (TrackEval's
                       HOTA, CLEAR, Identity and Count on KITTI-MOTS / MOTSChallenge)
``compat.ctc``         ``evaluate_sequence``, ``evaluate_all`` (py-ctcmetrics: the Cell
                       Tracking Challenge's SEG, DET, TRA, ... of CTC folders)
=====================  ===============================================================

Switching is an import change::

    from segconsist.compat.stardist import matching   # was: from stardist.matching import matching

Each module documents the conventions it keeps, the quirks of the original it
reproduces by default, and the keyword that turns each quirk off. None of them imports
the original package.
"""

import importlib

__all__ = ["skimage", "sklearn", "stardist", "cellpose", "davis", "coco", "trackeval", "ctc"]


def __getattr__(name):
    if name in __all__:
        return importlib.import_module(f"{__name__}.{name}")
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
