"""DDS defaults of mip_balance's processes: quick rediscovery on Fast DDS (no rclpy here).

A participant that joins a running graph late is sometimes found only at the running
participants' next periodic announcement, every 3 s by default in Fast DDS (a restarted
node, ``mip record`` or ``mip view`` beside a run); a reliable writer learns that a reader
of another process has its sample at the writer's next heartbeat, every 3 s by default
too. :func:`apply_dds_defaults` points Fast DDS at ``config/fastdds_discovery.xml``
(announce every 0.25 s, heartbeat every 0.1 s) before the process creates its participant
-- unless the user configured DDS already: a profiles file named in
``FASTRTPS_DEFAULT_PROFILES_FILE`` or ``FASTDDS_DEFAULT_PROFILES_FILE`` (even empty), or an
``RMW_IMPLEMENTATION`` other than Fast DDS. Child processes inherit it.
"""
from __future__ import annotations

import os

from mip_control.parameters.files import config_path

__all__ = ['PROFILE_NAME', 'apply_dds_defaults']

PROFILE_NAME = 'fastdds_discovery.xml'
_PROFILE_VARS = ('FASTRTPS_DEFAULT_PROFILES_FILE', 'FASTDDS_DEFAULT_PROFILES_FILE')


def apply_dds_defaults(environ=os.environ) -> str | None:
    """Use the package's Fast DDS profile unless DDS is configured; return its path (or
    ``None`` when nothing was changed)."""
    if any(name in environ for name in _PROFILE_VARS):
        return None
    if environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp') not in ('', 'rmw_fastrtps_cpp'):
        return None
    try:
        path = str(config_path(PROFILE_NAME))
    except FileNotFoundError:
        return None
    environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = path
    return path
