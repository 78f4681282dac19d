"""`genu controller` with another fault reaction table, for bench/bench_stop_reactions.py only.

argv[1] is a JSON object {fault code: reaction} laid over the chosen table (faults.REACTIONS); the
rest is the controller exactly as `genu controller` runs it (controller.app.main). No setting of the
product changes the table: measuring the alternatives needs this explicit bench entry point.
"""

from __future__ import annotations

import json
import sys

from controller.app import main
from controller.safety.faults import REACTIONS, FaultCode, FaultReaction

if __name__ == "__main__":
    overrides = json.loads(sys.argv[1])
    table = {**REACTIONS, **{FaultCode(k): FaultReaction(v) for k, v in overrides.items()}}
    sys.exit(main(sys.argv[2:], reactions=table))
