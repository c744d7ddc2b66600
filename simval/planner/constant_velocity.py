"""The built-in sampling planner fed constant-velocity forecasts instead of the predictor's: the baseline that
answers whether the predicted trajectories make navigation better (same planner, same episodes, only the forecast
differs).

``ConstantVelocityPlanner`` (``simval.planner:ConstantVelocityPlanner``) ignores ``Observation.predictions`` and
extrapolates every confirmed track with its tracked velocity, one mode of probability 1, over the predictor's own
horizon and time step (so the intrusion cost and the contact risk integrate over the same future).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np

from perception.core.types import Predictions, Tracks
from simval.planner.api import Observation
from simval.planner.forecast import AgentForecast
from simval.planner.sampling import Plan, SamplingPlanner

DEFAULT_STEPS = 12  # the shipped simulator RTMCT's horizon: 12 steps of 0.1 s


def cv_forecast(tracks: Tracks, steps: int, dt: float) -> AgentForecast:
    """Every track moving on with its velocity: (M, 1, steps + 1, 2) positions, step 0 = now, score 1."""
    M = len(tracks)
    if M == 0:
        return AgentForecast.empty(dt)
    now = tracks.boxes[:, :2]
    vel = tracks.velocities[:, :2] if len(tracks.velocities) == M else np.zeros((M, 2))
    t = np.arange(steps + 1) * dt
    trajs = now[:, None, None, :] + vel[:, None, None, :] * t[None, None, :, None]
    return AgentForecast(
        trajs=trajs,
        scores=np.ones((M, 1)),
        half_sizes=tracks.boxes[:, 3:5] / 2.0,
        yaws=tracks.boxes[:, 6].copy(),
        labels=np.asarray(tracks.labels, dtype=np.int64),
        dt=float(dt),
    )


def horizon_of(predictions: Predictions) -> tuple[int, float]:
    """(steps, dt) of the predictor's output; the shipped RTMCT's when it predicted nothing this frame."""
    steps = predictions.trajs.shape[2] if len(predictions) and predictions.trajs.ndim == 4 else DEFAULT_STEPS
    return int(steps), float(predictions.dt)


class ConstantVelocityPlanner(SamplingPlanner):
    """``SamplingPlanner`` (with its recovery) planning against constant-velocity forecasts of the tracks."""

    def plan(self, observation, *args, **kwargs) -> Plan:
        if not isinstance(observation, Observation):
            return super().plan(observation, *args, **kwargs)
        steps, dt = horizon_of(observation.predictions)
        forecast = cv_forecast(observation.tracks, steps, dt)
        return super().plan(replace(observation, forecast=forecast))
