"""The deadline-scheduled real-time loop."""

from controller.loop.clock import DEFAULT_SPIN_MARGIN_S, Clock, ManualClock, MonotonicClock
from controller.loop.deadline import DeadlineLoop, TickFunction, TickStart, TickTiming
from controller.loop.realtime import RealtimeOptions, RealtimeSession, notifier_threads
from controller.loop.stats import DurationSummary, LoopStats, RunningHistogram

__all__ = [
    "DEFAULT_SPIN_MARGIN_S",
    "Clock",
    "DeadlineLoop",
    "DurationSummary",
    "LoopStats",
    "ManualClock",
    "MonotonicClock",
    "RealtimeOptions",
    "RealtimeSession",
    "RunningHistogram",
    "TickFunction",
    "TickStart",
    "TickTiming",
    "notifier_threads",
]
