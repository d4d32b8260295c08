"""Keep freed memory in the process, for the stages that allocate and free the same sizes over and over.

glibc's malloc serves blocks above a threshold (at most 32 MB by default) with
their own ``mmap`` and unmaps them when freed, and trims the heap's free top
back to the kernel. Each new block is then faulted in and zeroed page by page.
On a virtual machine that reports free pages to its host (Firecracker's free
page reporting, as on the project's 2-core machine), a page faulted in again
after it was reported costs far more: 4 GB took 1.3-12 s to touch, against
0.2 s to write again. manifold3d's Booleans free and allocate the same large
vectors many times, so a band Boolean spent a quarter of its CPU in the kernel.

:func:`retain_freed_memory` raises both thresholds, so freed blocks stay in the
heap and are reused. The cost is fragmentation: the peak resident memory of
the stages that use it rises (``docs/performance.md``, issue 17, nineteenth
round), which their memory estimates carry (:data:`bonepipe.resources.model.RETAINED_HEAP`).
"""

from __future__ import annotations

import ctypes
import ctypes.util
import logging

log = logging.getLogger("bonepipe")

# mallopt's parameters (malloc.h)
_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
# mallopt takes an int: the largest threshold it accepts
_INT_MAX = 2**31 - 1


def retain_freed_memory(mmap_threshold_bytes: int = 1 << 30, trim_threshold_bytes: int = 1 << 30) -> bool:
    """Make glibc's malloc keep freed blocks up to a size in the heap, for reuse (whole process).

    Parameters
    ----------
    mmap_threshold_bytes : int
        Blocks of at least this size still get their own mapping (given back
        to the kernel when freed); smaller ones come from the heap. In
        (0, 2**31 - 1].
    trim_threshold_bytes : int
        Free memory at the heap's top is given back only beyond this. In
        (0, 2**31 - 1].

    Returns
    -------
    bool
        True if set; False where the C library is not glibc (nothing changes).

    Raises
    ------
    ValueError
        If a threshold is outside (0, 2**31 - 1].
    """
    for name, value in (("mmap", mmap_threshold_bytes), ("trim", trim_threshold_bytes)):
        if not 0 < value <= _INT_MAX:
            raise ValueError(f"the {name} threshold must be in (0, {_INT_MAX}] bytes, got {value}")
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    done = mallopt(_M_MMAP_THRESHOLD, int(mmap_threshold_bytes)) == 1
    done = mallopt(_M_TRIM_THRESHOLD, int(trim_threshold_bytes)) == 1 and done
    if done:
        log.debug("malloc keeps freed blocks under %d MB in the heap", mmap_threshold_bytes >> 20)
    return done
