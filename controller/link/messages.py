"""The link's messages, whose home is the contract (controller/contract/messages.py)."""

from controller.contract.messages import CommandKind, Reply, TelemetrySample

__all__ = ["CommandKind", "Reply", "TelemetrySample"]
