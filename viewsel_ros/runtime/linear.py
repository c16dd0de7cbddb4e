"""Numpy-only prediction of the per-view linear detectors (``viewsel.svm/1`` arrays).

Classifying from a model bundle must need only numpy and onnxruntime, so everything a running
verifier computes from a linear detector's stored arrays lives here, and nothing in this module's
import chain imports scikit-learn. :class:`viewsel_ros.learn.svm.SVMDetector` delegates its
prediction methods to the functions below, so the math is written once.

``margin = ((x - mean) / scale) @ coef.T + intercept``; two classes have one output (positive
means ``classes[1]``), more classes one-vs-rest outputs. The class is the sign (two classes) or
the argmax of the margins; the calibrated probability is ``sigmoid(calib_a * margin + calib_b)``
(two classes: ``[1 - p, p]``; more: each output's sigmoid, normalised to sum 1).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from viewsel_ros.errors import BundleError, DataError

__all__ = [
    "RETRAIN",
    "SVM_ARRAYS_FORMAT",
    "LinearDetectorRuntime",
    "check_detector_arrays",
    "decisions_to_index",
    "features_2d",
    "linear_decisions",
    "proba_from_decisions",
    "sigmoid",
]

#: ``format`` entry of a detector's arrays (:meth:`viewsel_ros.learn.svm.SVMDetector.to_arrays`).
SVM_ARRAYS_FORMAT = "viewsel.svm/1"
#: The fix named when stored arrays are unusable.
RETRAIN = "retrain with `viewsel train`"


def linear_decisions(X: np.ndarray, mean: np.ndarray, scale: np.ndarray, coef: np.ndarray,
                     intercept: np.ndarray) -> np.ndarray:
    """Margins ``((X - mean) / scale) @ coef.T + intercept``, shaped (n, n_outputs).

    Args:
        X: (n, D) features (float64).
        mean, scale: (D,) standardization.
        coef: (n_outputs, D) weights on standardized features.
        intercept: (n_outputs,).
    """
    return ((X - mean) / scale) @ coef.T + intercept


def decisions_to_index(dec: np.ndarray) -> np.ndarray:
    """Class indices from decision values shaped (n, n_outputs).

    One output (two classes): index 1 where the value is > 0. Several outputs (one-vs-rest): the
    index of the largest value.
    """
    dec = np.asarray(dec)
    if dec.ndim == 1 or dec.shape[-1] == 1:
        d = dec.reshape(dec.shape[0], -1)[:, 0] if dec.ndim > 1 else dec
        return (d > 0).astype(np.intp)
    return np.argmax(dec, axis=-1).astype(np.intp)


def sigmoid(z: np.ndarray) -> np.ndarray:
    """``1 / (1 + exp(-z))`` without overflow."""
    return np.exp(-np.logaddexp(0.0, -z))


def proba_from_decisions(dec: np.ndarray, calib_a: np.ndarray, calib_b: np.ndarray) -> np.ndarray:
    """Calibrated class probabilities from margins.

    Args:
        dec: (..., n_outputs) margins; one output means two classes.
        calib_a, calib_b: (n_outputs,) sigmoid parameters, or arrays broadcasting against ``dec``
            (e.g. (n_views, n_outputs) for ``dec`` shaped (m, n_views, n_outputs)).

    Returns:
        (..., n_classes) probabilities summing to 1 along the last axis.
    """
    dec = np.asarray(dec, dtype=np.float64)
    p = sigmoid(np.asarray(calib_a) * dec + np.asarray(calib_b))
    if dec.shape[-1] == 1:
        return np.concatenate([1.0 - p, p], axis=-1)
    p = np.maximum(p, 1e-300)
    return p / p.sum(axis=-1, keepdims=True)


def check_detector_arrays(d: Mapping[str, np.ndarray], classes: Sequence[str] | None = None,
                          n_features: int | None = None, where: str = "detector",
                          keys: Sequence[str] | None = None) -> None:
    """Check that ``d`` (``viewsel.svm/1`` arrays) describes a usable detector.

    Args:
        d: the arrays.
        classes: expected class names, if known.
        n_features: expected feature dimension, if known.
        where: what to name in the error (e.g. ``weights.npz: detector/view_03``).
        keys: keys that must be present (default: the ones prediction needs).

    Raises:
        BundleError: a key is missing, a shape or value is inconsistent.
    """
    fix = RETRAIN
    need = tuple(keys) if keys is not None else ("format", "classes", "mean", "scale", "coef", "intercept",
                                                 "calib_a", "calib_b")
    missing = [k for k in need if k not in d]
    if missing:
        raise BundleError(where, f"lacks the arrays {missing}", fix)
    if str(np.asarray(d["format"])) != SVM_ARRAYS_FORMAT:
        raise BundleError(where, f"has format {str(np.asarray(d['format']))!r}, expected {SVM_ARRAYS_FORMAT!r}", fix)
    cl = np.asarray(d["classes"])
    if cl.dtype.kind != "U" or cl.ndim != 1 or cl.size < 2:
        raise BundleError(where, f"classes must be a 1-D unicode array of >= 2 names, got {cl.dtype} "
                          f"{cl.shape}", fix)
    if classes is not None and [str(c) for c in cl] != [str(c) for c in classes]:
        raise BundleError(where, f"classes {cl.tolist()} differ from the model's {list(classes)}", fix)
    n_out = 1 if cl.size == 2 else cl.size
    coef = np.asarray(d["coef"])
    if coef.ndim != 2 or coef.shape[0] != n_out:
        raise BundleError(where, f"coef has shape {coef.shape}, expected ({n_out}, D)", fix)
    D = coef.shape[1]
    if n_features is not None and D != int(n_features):
        raise BundleError(where, f"coef has shape {coef.shape}: {D} features, but the model's feature kind "
                          f"has {n_features}", fix)
    for key, shape in (("mean", (D,)), ("scale", (D,)), ("intercept", (n_out,)),
                       ("calib_a", (n_out,)), ("calib_b", (n_out,))):
        arr = np.asarray(d[key])
        if arr.shape != shape or arr.dtype.kind != "f":
            raise BundleError(where, f"{key} has shape {arr.shape} ({arr.dtype}), expected {shape} floats", fix)
    for key in ("coef", "mean", "scale", "intercept", "calib_a", "calib_b"):
        if not np.isfinite(np.asarray(d[key])).all():
            raise BundleError(where, f"{key} contains NaN or infinity", fix)
    if (np.asarray(d["scale"]) <= 0).any():
        raise BundleError(where, "scale has non-positive entries", fix)


def features_2d(X: Any, D: int, where: str) -> tuple[np.ndarray, bool]:
    """(n, D) float64 features from (D,) or (n, D); also whether the input was one vector."""
    try:
        A = np.asarray(X, dtype=np.float64)
    except (TypeError, ValueError):
        raise DataError(where, "features are not numeric", "pass a float array shaped (D,) or (n, D)") from None
    single = A.ndim == 1
    if single:
        A = A[None]
    if A.ndim != 2 or A.shape[0] == 0:
        raise DataError(where, f"features must be shaped (D,) or (n, D), got {np.shape(X)}",
                        "pass one feature vector per image")
    if A.shape[1] != D:
        raise DataError(where, f"features have {A.shape[1]} dimensions, the model expects {D}",
                        "use the feature kind the model was trained on")
    if not np.isfinite(A).all():
        raise DataError(where, "features contain NaN or infinity", "re-extract the image's features")
    return A, single


class LinearDetectorRuntime:
    """Predict-only detector rebuilt from ``viewsel.svm/1`` arrays (numpy only).

    Gives exactly what :class:`viewsel_ros.learn.svm.SVMDetector` gives on the same arrays (both
    call :func:`linear_decisions`, :func:`decisions_to_index` and :func:`proba_from_decisions`).

    Attributes:
        classes_: (k,) class names. mean_, scale_, coef_, intercept_, calib_a_, calib_b_: the arrays.
    """

    def __init__(self, classes: np.ndarray, mean: np.ndarray, scale: np.ndarray, coef: np.ndarray,
                 intercept: np.ndarray, calib_a: np.ndarray, calib_b: np.ndarray) -> None:
        self.classes_ = np.asarray(classes, dtype=str)
        self.mean_ = np.asarray(mean, dtype=np.float64)
        self.scale_ = np.asarray(scale, dtype=np.float64)
        self.coef_ = np.asarray(coef, dtype=np.float64)
        self.intercept_ = np.asarray(intercept, dtype=np.float64)
        self.calib_a_ = np.asarray(calib_a, dtype=np.float64)
        self.calib_b_ = np.asarray(calib_b, dtype=np.float64)

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray], where: str = "detector") -> LinearDetectorRuntime:
        """Rebuild from :meth:`SVMDetector.to_arrays` output.

        Raises:
            BundleError: the arrays are incomplete or inconsistent.
        """
        check_detector_arrays(d, where=where)
        return cls(*(np.asarray(d[k]).copy() for k in ("classes", "mean", "scale", "coef", "intercept",
                                                       "calib_a", "calib_b")))

    @property
    def n_features(self) -> int:
        return int(self.coef_.shape[1])

    def decision_function(self, X: Any) -> np.ndarray:
        """Signed margins: (n,) for two classes (positive means ``classes_[1]``), else (n, k)."""
        A, _ = features_2d(X, self.n_features, "detector")
        d = linear_decisions(A, self.mean_, self.scale_, self.coef_, self.intercept_)
        return d[:, 0] if d.shape[1] == 1 else d

    def predict(self, X: Any) -> np.ndarray:
        """Class names from the margins."""
        d = self.decision_function(X)
        return self.classes_[decisions_to_index(d if d.ndim == 2 else d[:, None])]

    def predict_proba(self, X: Any) -> np.ndarray:
        """Calibrated class probabilities, (n, n_classes), columns in ``classes_`` order."""
        d = self.decision_function(X)
        return proba_from_decisions(d if d.ndim == 2 else d[:, None], self.calib_a_, self.calib_b_)
