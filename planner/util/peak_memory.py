"""Peak resident memory of this process, read from Linux's ``/proc/self``.

The kernel keeps the high-water mark of the resident set (``VmHWM``); writing ``5`` to
``/proc/self/clear_refs`` resets it to the current RSS, so "peak above a baseline" measures
what one piece of work took even after earlier work peaked higher. Where that file cannot be
written (not Linux, or no permission) callers fall back to ``ru_maxrss``, the peak since the
process began. Memory in KiB.
"""

from __future__ import annotations

from typing import Optional


def status_kib(key: str) -> Optional[int]:
    """A ``kB`` field of ``/proc/self/status`` (``VmRSS``, ``VmHWM``, …), or None if unreadable."""
    try:
        with open("/proc/self/status") as fh:
            for line in fh:
                if line.startswith(key + ":"):
                    return int(line.split()[1])
    except OSError:
        return None
    return None


def reset_peak() -> bool:
    """Reset the kernel's peak-RSS counter (``VmHWM``) to the current RSS; False if refused."""
    try:
        with open("/proc/self/clear_refs", "w") as fh:
            fh.write("5")
        return True
    except OSError:
        return False


def peak_kib(reset: bool) -> int:
    """The peak RSS in KiB: ``VmHWM`` if :func:`reset_peak` succeeded (``reset``), else
    ``ru_maxrss`` (the whole process's peak: an over-estimate of the work since)."""
    if reset:
        return status_kib("VmHWM") or 0
    import resource

    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
