"""The master's code generator moved to :mod:`cosim.master.tickloop`; this path keeps working."""
from cosim.master.tickloop import (OBSERVER, RECORDER, STOP, BlockTick, Gather, StopTest, TickLoop,
                                   TickSpec, bind)

__all__ = ["Gather", "BlockTick", "StopTest", "TickSpec", "TickLoop", "bind",
           "RECORDER", "OBSERVER", "STOP"]
