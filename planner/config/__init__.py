"""Scenes: what a scene is (:mod:`~planner.config.specs`) and how a scene file is read and
validated (:mod:`~planner.config.scene_file`); docs/method.md §2 and §9."""

from planner.config.network_graph import NetworkArrays
from planner.config.scene_file import load_scene, parse_scene
from planner.config.specs import (FLOW_KINDS, NETWORK_KINDS, ROBOT_RADIUS, VESSEL_KEYS,
                                  VESSEL_KINDS, CellSpec, FlowKind, FlowSpec, PulsatileSpec,
                                  RbcSpec, RobotSpec, SceneSpec, TrackingSpec, VesselKind,
                                  VesselSpec, default_endpoints)

__all__ = ["FLOW_KINDS", "NETWORK_KINDS", "ROBOT_RADIUS", "VESSEL_KEYS", "VESSEL_KINDS",
           "CellSpec", "FlowKind", "FlowSpec", "NetworkArrays", "PulsatileSpec", "RbcSpec",
           "RobotSpec", "SceneSpec", "TrackingSpec", "VesselKind", "VesselSpec",
           "default_endpoints", "load_scene", "parse_scene"]
