"""Time-optimal timing along a fixed path (TOPP-RA).

=============================  ===========================================================
module                         step
=============================  ===========================================================
:mod:`.check`                  path limits (and a lower-mobility robot's manifold) on the path
:mod:`.rows`                   the limits' stage rows, assembled per stage
:mod:`._core`                  backward (controllable sets) and forward passes, compiled
:mod:`.solve`                  one solve, and the adaptive loop that certifies the limits
:mod:`.certificate`            the discretisation bound between check points
:mod:`.local_bound`            the segment-by-segment bound, and the stretch that meets it
:mod:`.toppath`                :func:`time_optimal_along_path`, the entry point
=============================  ===========================================================
"""

from .toppath import time_optimal_along_path

__all__ = ["time_optimal_along_path"]
