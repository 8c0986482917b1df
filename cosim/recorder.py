"""The observers of a run moved to :mod:`cosim.master.observers`; this path keeps working."""
from cosim.master.observers import (GROWTH, RESERVE_BYTES, Observer, Progress, Recorder, SignalView,
                                    read_csv, write_csv)

__all__ = ["Recorder", "Observer", "Progress", "SignalView", "write_csv", "read_csv",
           "RESERVE_BYTES", "GROWTH"]
