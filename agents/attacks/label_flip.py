"""``label_flip``: trains on the negated label (the ESS asked to push where it should pull)."""

from __future__ import annotations

import numpy as np

from fedgrid.agents.attacks.base import TRAINING, Attack


class LabelFlip(Attack):
    name, stage = "label_flip", TRAINING
    summary = "trains on the negated label"

    @staticmethod
    def labels(y: np.ndarray) -> np.ndarray:
        return -np.asarray(y)
