"""What a replay computed (:class:`ReplayResult`), held apart from the code that computes and writes it.

:func:`repro.replays.pipeline.replay` fills it and :func:`repro.replays.outputs.write_replay` writes it; both import
it from here, so the pipeline can use the outputs' summaries without the outputs importing the pipeline back.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from repro.core.analysis import RunMetrics
from repro.io import vicon
from repro.io.replay_config import ReplayConfig
from repro.replays.controller import ControllerReplay
from repro.replays.states import ReplayStates

__all__ = ["ReplayResult"]


@dataclass
class ReplayResult:
    """Everything a replay computed (``config``, ``states``, ``metrics``, ``controller``: None without a
    config; ``controller`` also None when the controller replay was not asked for)."""

    log: vicon.ViconLog
    config: ReplayConfig | None = None
    states: ReplayStates | None = None
    metrics: RunMetrics | None = None
    controller: ControllerReplay | None = None
    summary: dict = field(default_factory=dict)
