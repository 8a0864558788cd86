"""Shared vocabulary of the six-strut spherical tensegrity robot.

Everything that more than one package needs to agree on lives here and nowhere else:

* :mod:`.robot` -- topology (nodes, struts, tendons, virtual edges), the 20 surface
  triangles TC-1..TC-8 / TO-1..TO-12, their adjacency and outward normals;
* :mod:`.symmetry` -- the pyritohedral symmetry group and the permutations it induces;
* :mod:`.parameters` -- nominal parameters of the physical prototype, units and ranges;
* :mod:`.interfaces` -- topic/service names, QoS and typed message dataclasses;
* :mod:`.records` -- trial records as flat string maps (no ROS import);
* :mod:`.conversions` -- lossless conversions to and from common_interfaces messages.

All quantities are SI (REP-103). Millimetres, grams and degrees appear only at
user-facing edges (tables, CLIs, reports) and are always labelled.
"""
from __future__ import annotations

__version__ = "0.1.0"

# DDS on loopback for real where the settings say LOCALHOST (before any participant
# exists; a user's own Fast DDS profile is kept): see tensegrity_msgs_py.dds.
from .dds import confine_dds_to_loopback as _confine_dds_to_loopback

_confine_dds_to_loopback()
