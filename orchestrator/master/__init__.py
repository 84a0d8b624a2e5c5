"""The system and the master that steps it.

- :mod:`.component` - the component interface and the capabilities read once each;
- :mod:`.system` - building the components from a scenario and checking the wiring
  (names, causalities, kinds, arrays), algebraic loops, model-exchange groups;
- :mod:`.algorithm` - the fixed-step multi-rate master: ticks, exchange order, loops,
  step control, stop requests, batches;
- :mod:`.manipulators` - what changes a running system from outside (scenario events);
- :mod:`.model_exchange` - CVODE over a group of model-exchange FMUs.
"""

from .algorithm import Master

__all__ = ["Master"]
