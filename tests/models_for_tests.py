"""Deliberately broken or nosy models, used by the harness tests through `module:Class`."""

from __future__ import annotations

import dataclasses

import numpy as np

from oostraj_bench.evaluation.protocol import Prediction


class _Base:
    def fit(self, train, val=None):
        self.seen_train = len(train)

    def _ok(self, inputs):
        B, T = inputs.target_sensor.shape[:2]
        return np.full((B, T, 4), 10.0), np.full((B, inputs.horizon, 4), 10.0)


class WrongShape(_Base):
    def predict(self, inputs):
        den, fut = self._ok(inputs)
        return Prediction(den, fut[:, :-1])


class HasNaN(_Base):
    def predict(self, inputs):
        den, fut = self._ok(inputs)
        fut[3, 2, 1] = np.nan
        return Prediction(den, fut)


class NotAPrediction(_Base):
    def predict(self, inputs):
        return {"denoised_box": 1}


class Snoop(_Base):
    """Looks for the target's truth in what predict() receives, and tries to edit the inputs."""

    def predict(self, inputs):
        names = {f.name for f in dataclasses.fields(inputs)}
        assert not names & {"box_obs", "box_future", "world_obs", "world_future", "camera_P"}
        try:
            inputs.target_sensor[0, 0, 0] = 0.0
            raise AssertionError("inputs are writable")
        except ValueError:
            pass
        den, fut = self._ok(inputs)
        return Prediction(den, fut)


class Seeded(_Base):
    def __init__(self, scale: float = 1.0, seed: int = -1):
        self.scale, self.seed = scale, seed

    def predict(self, inputs):
        den, fut = self._ok(inputs)
        return Prediction(den * self.scale + self.seed, fut)


class Sleepy(_Base):
    """Sleeps a known time in fit (0.3 s) and in predict (0.2 s), using next to no CPU."""

    FIT_S, PREDICT_S = 0.3, 0.2

    def fit(self, train, val=None):
        import time

        time.sleep(self.FIT_S)

    def predict(self, inputs):
        import time

        time.sleep(self.PREDICT_S)
        den, fut = self._ok(inputs)
        return Prediction(den, fut)


class Slow(_Base):
    """Sleeps in fit (a fit long enough to be interrupted, using no CPU): ``fit_s`` seconds, or
    ``$SLOW_FIT_S`` where set (so that a resumed run of the same entries can be quick)."""

    def __init__(self, fit_s: float = 3.0):
        self.fit_s = fit_s

    def fit(self, train, val=None):
        import os
        import time

        time.sleep(float(os.environ.get("SLOW_FIT_S", self.fit_s)))

    def predict(self, inputs):
        den, fut = self._ok(inputs)
        return Prediction(den, fut)
