"""Lab daemons that connect real hardware to the mission's key expressions.

The e-puck2 bridge (microphones in, wheel commands out) and the motion-capture bridge
(poses in) publish the same keys as ``swarm-sim``, so an agent cannot tell the lab from
the simulator. They arrive with their own issue; this package is their home.
"""
