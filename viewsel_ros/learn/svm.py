"""The per-view outcome detector: a class-balanced linear SVM on standardized features.

:class:`SVMDetector` is the scikit-learn style estimator (``fit`` / ``predict`` /
``decision_function`` / ``predict_proba``) that the model bundle stores as plain arrays
(:meth:`SVMDetector.to_arrays`, :meth:`SVMDetector.from_arrays`). It is solved by the batched SMO
and calibrated by the one Platt fit of :mod:`viewsel_ros.learn.smo`; its prediction math is
:mod:`viewsel_ros.runtime.linear`'s (numpy only), which
:class:`~viewsel_ros.runtime.linear.LinearDetectorRuntime` uses at run time on the same arrays.

Conventions: labels are class-name strings; ``classes_`` is sorted. Two classes use one decision
function (positive means ``classes_[1]``); more classes use one-vs-rest, each binary problem
balanced on its own (positives and negatives weigh the same in total). The hinge loss weight of a
trial is ``C * n / (2 * n_its_side)`` (scikit-learn's ``class_weight="balanced"``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin
from sklearn.model_selection import StratifiedKFold

from viewsel_ros.errors import ConfigError, DataError
from viewsel_ros.learn.smo import as_features_2d, balanced_C, binary_targets, oof_decisions, platt, smo, standardize_stats
from viewsel_ros.runtime.linear import (
    SVM_ARRAYS_FORMAT,
    LinearDetectorRuntime,
    check_detector_arrays,
    decisions_to_index,
    linear_decisions,
    proba_from_decisions,
)

__all__ = ["ARRAYS_FORMAT", "SVMDetector"]

#: Value of the ``format`` entry of :meth:`SVMDetector.to_arrays`.
ARRAYS_FORMAT = SVM_ARRAYS_FORMAT

_CALIBRATIONS = ("sigmoid", "none")


# ----------------------------------------------------------------------------- estimator
class SVMDetector(ClassifierMixin, BaseEstimator):
    """Class-balanced linear SVM on standardized features, with a calibrated confidence.

    Standardization (mean, population std; constant features get scale 1) is learned on the
    training rows only. Two classes use one decision function (positive means ``classes_[1]``),
    more classes one-vs-rest. ``predict`` follows the margins (``decision_function``);
    ``predict_proba`` maps each margin through a sigmoid fitted by Platt scaling on
    *out-of-fold* margins of the training set (``calibration_folds`` stratified folds), because a
    linear SVM on ~1000-d features separates its own training set perfectly and in-sample margins
    say nothing about confidence. The sigmoid's slope is kept >= 0 (anti-informative out-of-fold
    margins give a flat sigmoid at the base rate). Platt's intercept may move the 0.5 point away
    from margin 0, so near the boundary ``argmax(predict_proba)`` can differ from ``predict``.

    Args:
        C: regularisation of the hinge loss.
        calibration: ``"sigmoid"`` (Platt on out-of-fold margins) or ``"none"`` (``sigmoid(margin)``).
        calibration_folds: folds of the out-of-fold margins (reduced to the smallest class count;
            below 2 the detector falls back to ``"none"`` and sets ``calibrated_ = False``).
        random_state: seed of the calibration folds.
        tol: dual solver tolerance (as libsvm's ``tol``).

    Attributes:
        classes_: sorted class names (unicode array).
        mean_, scale_: (D,) standardization.
        coef_: (n_outputs, D) weights on standardized features; intercept_: (n_outputs,).
        calib_a_, calib_b_: (n_outputs,) sigmoid ``p = 1 / (1 + exp(-(a * margin + b)))``.
        calibrated_: whether calib_* were fitted on out-of-fold margins.
        n_features_in_: D.
    """

    def __init__(self, C: float = 1.0, calibration: str = "sigmoid", calibration_folds: int = 3,
                 random_state: int | None = 0, tol: float = 1e-3) -> None:
        self.C = C
        self.calibration = calibration
        self.calibration_folds = calibration_folds
        self.random_state = random_state
        self.tol = tol

    # -- fitting
    def _check_params(self) -> None:
        if not (isinstance(self.C, (int, float, np.number)) and float(self.C) > 0):
            raise ConfigError("SVMDetector.C", f"must be a positive number, got {self.C!r}", "use e.g. C=1.0")
        if self.calibration not in _CALIBRATIONS:
            raise ConfigError("SVMDetector.calibration", f"unknown calibration {self.calibration!r}",
                              f"one of {_CALIBRATIONS}")
        if int(self.calibration_folds) < 2:
            raise ConfigError("SVMDetector.calibration_folds", f"must be >= 2, got {self.calibration_folds!r}",
                              "use e.g. 3")
        if not float(self.tol) > 0:
            raise ConfigError("SVMDetector.tol", f"must be > 0, got {self.tol!r}", "use e.g. 1e-3")

    def fit(self, X: Any, y: Any) -> SVMDetector:
        """Fit standardization, the SVM(s) and the calibration.

        Args:
            X: (n, D) features of one view.
            y: (n,) class names.

        Returns:
            self.

        Raises:
            DataError: bad shapes or values, or a single class in ``y``.
            ConfigError: invalid hyper-parameters.
        """
        self._check_params()
        where = "SVMDetector.fit"
        Xf = as_features_2d(X, where)
        labels = np.asarray(y).astype(str).ravel()
        if labels.shape[0] != Xf.shape[0]:
            raise DataError(where, f"{Xf.shape[0]} feature rows but {labels.shape[0]} labels",
                            "pass one label per trial")
        classes, y_idx = np.unique(labels, return_inverse=True)
        if classes.size < 2:
            raise DataError(where, f"the training labels hold a single class {classes.tolist()} "
                            f"({labels.size} trials); a detector needs at least two",
                            "record trials of the other outcome(s) too")
        k = classes.size
        mean, scale = standardize_stats(Xf)
        Z = (Xf - mean) / scale
        K = Z @ Z.T
        ypm = binary_targets(y_idx, k)
        valid = np.ones_like(ypm, dtype=bool)
        Cb = balanced_C(ypm, valid, float(self.C))
        alpha, b0 = smo(K[None], np.zeros(ypm.shape[0], dtype=np.intp), ypm, Cb, valid, float(self.tol))
        self.classes_ = classes
        self.mean_ = mean
        self.scale_ = scale
        self.coef_ = (alpha * ypm) @ Z
        self.intercept_ = b0
        self.n_features_in_ = Xf.shape[1]
        self._fit_calibration(Xf, y_idx, ypm)
        return self

    def _fit_calibration(self, Xf: np.ndarray, y_idx: np.ndarray, ypm: np.ndarray) -> None:
        n_out = ypm.shape[0]
        self.calib_a_ = np.ones(n_out)
        self.calib_b_ = np.zeros(n_out)
        self.calibrated_ = False
        if self.calibration == "none":
            return
        nfold = min(int(self.calibration_folds), int(np.bincount(y_idx).min()))
        if nfold < 2:
            return
        skf = StratifiedKFold(n_splits=nfold, shuffle=True, random_state=self.random_state)
        folds = list(skf.split(np.zeros(len(y_idx)), y_idx))
        dec = oof_decisions(Xf, y_idx, self.classes_.size, folds, C=float(self.C), tol=float(self.tol))
        oof = np.empty((len(y_idx), n_out))
        for (_, te), d in zip(folds, dec):
            oof[te] = d
        for o in range(n_out):
            self.calib_a_[o], self.calib_b_[o] = platt(oof[:, o], ypm[o] > 0)
        self.calibrated_ = True

    # -- prediction
    def _check_fitted(self) -> None:
        if not hasattr(self, "coef_"):
            from sklearn.exceptions import NotFittedError

            raise NotFittedError("this SVMDetector is not fitted yet; call fit or from_arrays first")

    def decision_function(self, X: Any) -> np.ndarray:
        """Signed margins: (n,) for two classes (positive means ``classes_[1]``), else (n, k)."""
        self._check_fitted()
        Xf = as_features_2d(X, "SVMDetector.decision_function")
        if Xf.shape[1] != self.coef_.shape[1]:
            raise DataError("SVMDetector", f"features have {Xf.shape[1]} dimensions, the detector expects "
                            f"{self.coef_.shape[1]}", "use the feature kind the detector was trained on")
        d = linear_decisions(Xf, self.mean_, self.scale_, self.coef_, self.intercept_)
        return d[:, 0] if d.shape[1] == 1 else d

    def predict(self, X: Any) -> np.ndarray:
        """Class names from the margins."""
        d = self.decision_function(X)
        return self.classes_[decisions_to_index(d if d.ndim == 2 else d[:, None])]

    def predict_proba(self, X: Any) -> np.ndarray:
        """Calibrated class probabilities, (n, n_classes), rows sum to 1, columns in ``classes_`` order."""
        d = self.decision_function(X)
        return proba_from_decisions(d[:, None] if d.ndim == 1 else d, self.calib_a_, self.calib_b_)

    # -- plain arrays (model bundle)
    _ARRAY_KEYS = ("format", "classes", "mean", "scale", "coef", "intercept", "calib_a", "calib_b",
                   "calibrated", "C", "calibration", "calibration_folds", "random_state", "tol")

    def to_arrays(self) -> dict[str, np.ndarray]:
        """The fitted detector as plain numpy arrays (no object dtype; ``np.savez`` without pickle)."""
        self._check_fitted()
        return {
            "format": np.array(ARRAYS_FORMAT),
            "classes": np.asarray(self.classes_, dtype=str),
            "mean": np.asarray(self.mean_, dtype=np.float64),
            "scale": np.asarray(self.scale_, dtype=np.float64),
            "coef": np.asarray(self.coef_, dtype=np.float64),
            "intercept": np.asarray(self.intercept_, dtype=np.float64),
            "calib_a": np.asarray(self.calib_a_, dtype=np.float64),
            "calib_b": np.asarray(self.calib_b_, dtype=np.float64),
            "calibrated": np.array(bool(self.calibrated_)),
            "C": np.array(float(self.C)),
            "calibration": np.array(str(self.calibration)),
            "calibration_folds": np.array(int(self.calibration_folds)),
            "random_state": np.array(-1 if self.random_state is None else int(self.random_state)),
            "tol": np.array(float(self.tol)),
        }

    @classmethod
    def check_arrays(cls, d: Mapping[str, np.ndarray], classes: Sequence[str] | None = None,
                     n_features: int | None = None, where: str = "detector") -> None:
        """Check that ``d`` (from :meth:`to_arrays`) describes a usable detector.

        Args:
            d: the arrays.
            classes: expected class names, if known.
            n_features: expected feature dimension, if known.
            where: what to name in the error (e.g. ``weights.npz: detector/view_03``).

        Raises:
            BundleError: a key is missing, a shape or value is inconsistent.
        """
        check_detector_arrays(d, classes, n_features, where, keys=cls._ARRAY_KEYS)

    @classmethod
    def from_arrays(cls, d: Mapping[str, np.ndarray]) -> SVMDetector:
        """Rebuild a predict-capable detector from :meth:`to_arrays` output (numpy only, no refit).

        Raises:
            BundleError: the arrays are incomplete or inconsistent.
        """
        cls.check_arrays(d)
        rs = int(np.asarray(d["random_state"]))
        det = cls(C=float(np.asarray(d["C"])), calibration=str(np.asarray(d["calibration"])),
                  calibration_folds=int(np.asarray(d["calibration_folds"])),
                  random_state=None if rs < 0 else rs, tol=float(np.asarray(d["tol"])))
        rt = LinearDetectorRuntime.from_arrays(d)  # the fitted arrays, converted as the runtime does
        for name in ("classes_", "mean_", "scale_", "coef_", "intercept_", "calib_a_", "calib_b_"):
            setattr(det, name, getattr(rt, name))
        det.calibrated_ = bool(np.asarray(d["calibrated"]))
        det.n_features_in_ = det.coef_.shape[1]
        return det
