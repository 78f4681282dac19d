"""Body-segment proportions the controller's assessments and the backend's requests share."""

from __future__ import annotations

#: Knee-to-ankle length per body height (Drillis & Contini 1966, in Winter 2009 Fig. 4.1).
SHANK_LENGTH_PER_HEIGHT = 0.246
