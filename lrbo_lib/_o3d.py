"""Open3D import in one place, with its console chatter turned down."""

import functools


@functools.lru_cache(maxsize=1)
def o3d():
    import open3d

    open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
    return open3d
