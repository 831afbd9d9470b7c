"""Jobs: one typed description of each kind of run (hair, garment, registration), made from argv, a batch row, a
Python call or the Blender operator alike, and the steps every front end runs it through (prepare: reading, units,
every up-front check; run: bind or load, apply per target, outputs, reports, pages; verdict: the failure rules, their
wording, the exit status).

    >>> from dresser.jobs import HairJob
    >>> HairJob(source_head="s.obj", target_head=["t.obj"], hair="h.obj", output="out.obj").levels
    5
"""

from . import garment, hair, options, paths, register, verdict
from .garment import GarmentJob
from .hair import HairJob
from .register import RegisterJob
from .verdict import Verdict

__all__ = ["HairJob", "GarmentJob", "RegisterJob", "Verdict", "hair", "garment", "register", "options", "paths",
           "verdict"]
