"""Chains of one to four motifs (eqs 20–21, 25): the names under which the beam search was
first written. The search itself is :mod:`brain.planning.chooser`; :func:`beam_chains` is
:func:`brain.planning.plan_chain`. New code should import :mod:`brain.planning`."""

from __future__ import annotations

from brain.planning import DEFAULT_BEAM, MAX_STEPS, Plan
from brain.planning import plan_chain as beam_chains

ChainPlan = Plan

__all__ = ["DEFAULT_BEAM", "MAX_STEPS", "ChainPlan", "beam_chains"]
