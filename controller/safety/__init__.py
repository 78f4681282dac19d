"""Safety supervisor: limits, watchdogs and fault reactions, checked every tick."""
