"""The DDS defaults of mip_balance's processes (no ROS)."""


def test_dds_defaults_only_where_dds_is_not_configured():
    """The package's Fast DDS profile (announce every 0.25 s, reliable writers' heartbeat
    every 0.1 s) is used unless the user named a profiles file or another RMW; it is a Fast
    DDS profile with those periods (the acknowledgement it brings to 0.1 s: the teleop's
    last zero cmd_vel, test_teleop_pty.py)."""
    import xml.etree.ElementTree as ET

    from mip_control.ros.dds import apply_dds_defaults
    env = {}
    path = apply_dds_defaults(env)
    assert env == {'FASTRTPS_DEFAULT_PROFILES_FILE': path}
    ns = {'f': 'http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles'}
    root = ET.parse(path).getroot()
    lease = root.find('f:participant/f:rtps/f:builtin/f:discovery_config/'
                      'f:leaseAnnouncement', ns)
    assert root.find('f:participant', ns).get('is_default_profile') == 'true'
    assert (int(lease.find('f:sec', ns).text), int(lease.find('f:nanosec', ns).text)) == \
        (0, 250_000_000)
    writer = root.find('f:data_writer', ns)
    beat = writer.find('f:times/f:heartbeatPeriod', ns)
    assert writer.get('is_default_profile') == 'true'
    assert (int(beat.find('f:sec', ns).text), int(beat.find('f:nanosec', ns).text)) == \
        (0, 100_000_000)
    for mine in ({'FASTRTPS_DEFAULT_PROFILES_FILE': ''}, {'FASTDDS_DEFAULT_PROFILES_FILE': 'x'},
                 {'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'}):
        env = dict(mine)
        assert apply_dds_defaults(env) is None and env == mine
