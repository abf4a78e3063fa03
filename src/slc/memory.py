"""Memory checks: refuse work whose buffers cannot fit before anything is allocated."""
import os

from slc.errors import InputError


def available_memory():
    """Bytes of memory this process may still use (MemAvailable; a large default elsewhere)."""
    try:
        with open("/proc/meminfo") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 8 << 30


def check_resolution(width, height, bytes_per_pixel, what="render"):
    """Refuse a resolution whose buffers cannot fit in memory, before allocating anything."""
    need = width * height * bytes_per_pixel
    have = int(os.environ.get("SLC_MEMORY_LIMIT", 0)) or available_memory()  # env: for tests
    if need > have:
        raise InputError(f"resolution {width}x{height} needs about {need / 2**30:.1f} GiB for this "
                         f"{what} but only {have / 2**30:.1f} GiB is available")
