"""The hierarchical planner as a lab runs it: one tracked frame in, one steering command out.

    nav = Navigator(load_scene("curved"), controller="greedy")
    answer = nav.step({"t": 0.0, "position": [0, 5, 1], "orientation": [0, 0, 1]})
    answer["turn"]  # the world-frame turn w1 e1 + w2 e2 ⊥ p to hold until the next frame

Each :meth:`Navigator.step` is the loop of :mod:`planner.hierarchy` for one control step, but
driven by the lab's clock and tracker instead of the simulator: the frame's position is where
the robot is believed to be (the tracker's latency is the lab's to compensate, or not), its
orientation is p; the global layer hands on the proxy along its guide and re-plans when the
robot stalls or strays (counted in frames: ``stall_steps`` frames, and every
``--replan-every`` frames), when a frame brings a new target, and when it brings cells it did
not know. The flow the controller is told of is the frame's ``flow`` if it
has one, else as ``flow_knowledge`` says: ``exact`` the scene's flow model at the position and
time, ``estimated`` the estimate from the frames (:class:`~planner.local.estimation.Estimator`),
``none`` still fluid.

Frames may come at any rate; their ``t`` must not go back. The world the controller senses is
the scene's vessel and cells plus every cell the frames have brought. Lengths a, times τ.
"""

from __future__ import annotations

import time as _clock
from typing import Any, Optional

import numpy as np

from planner.config import SceneSpec
from planner.errors import PlanningError, SceneError
from planner.geometry.placement import listed_cells
from planner.geometry.rbc import Cells
from planner.geometry.world import World
from planner.global_planner.planner import GlobalPlanner
from planner.global_planner.replanning import Replanner
from planner.hierarchy import LoopConfig
from planner.live.frames import Frame, FrameError, parse_frame
from planner.local.controllers import make_controller
from planner.local.estimation import FLOW_WINDOW, Estimator
from planner.local.policy_io import Policy
from planner.sim.dynamics import Simulator
from planner.sim.frame import local_frame


class Navigator:
    """Frames in, commands out, for one robot (module docstring).

    Parameters
    ----------
    scene : SceneSpec
        Vessel, known cells, flow and robot; its ``target`` is the first target unless
        ``target`` is given. ``robot.tracking`` is ignored: the lab's tracker is real.
    controller : {'policy', 'greedy', 'potential'}
    policy : Policy, optional
        For ``policy`` (default: the shipped one).
    loop : LoopConfig, optional
        Look-ahead, re-plan triggers, global map, local detour and flow knowledge.
    target : array_like, shape (3,), optional
    world : World, optional
        The scene's world, already built (default: ``World.from_scene(scene)``, the cells
        that ``plan`` and ``scene`` place).

    Raises
    ------
    PlanningError
        A target that is not a feasible robot centre, or that the global layer cannot reach.
    """

    def __init__(self, scene: SceneSpec, controller: str = "policy",
                 policy: Optional[Policy] = None, loop: Optional[LoopConfig] = None,
                 target=None, world: Optional[World] = None):
        self.scene = scene
        self.loop = loop or LoopConfig()
        self.world = world if world is not None else World.from_scene(scene)
        # The controller senses every cell known; the global layer plans on what its map
        # holds (``--global-map vessel``: the vessel alone), as in the simulated loop.
        self.sim = Simulator(self.world, scene.robot, scene.flow)
        self.ctrl = make_controller(controller, self.sim, policy, self.loop.local_detour)
        self.estimator = Estimator(scene.robot.v_sp, FLOW_WINDOW * scene.robot.control_dt)
        self.target = np.asarray(scene.target if target is None else target, dtype=float)
        self._planner = GlobalPlanner.build(self.loop.known_world(self.world), self.loop.spacing,
                                            endpoints=(scene.start, self.target))
        self._vessel_planner: Optional[GlobalPlanner] = None
        self._replanner: Optional[Replanner] = None
        self._plan = self._planner.plan(scene.start, self.target, guide=True,
                                        lookahead=self.loop.lookahead)
        self._waypoints = None
        self._last: Optional[Frame] = None
        self.frames = 0
        self.replans = 0

    # --- the known world --------------------------------------------------------------------

    def _with_cells(self, cells) -> Optional[World]:
        """The world with the cells a frame brings that are not known yet (the same centre,
        axis and scale within 1e-6 a), or None when every one is known already: a tracker
        may send what it sees in every frame."""
        new = listed_cells(self.world.vessel, cells)
        old = self.world.cells
        if len(old):
            close = lambda a, b: np.all(np.abs(a[:, None, :] - b[None, :, :]) <= 1e-6,  # noqa
                                        axis=2)
            known = (close(new.centers, old.centers) & close(new.axes, old.axes)
                     & (np.abs(new.scales[:, None] - old.scales[None, :]) <= 1e-6)).any(axis=1)
            new = Cells(new.centers[~known], new.axes[~known], new.scales[~known])
        if len(new) == 0:
            return None
        both = Cells(np.concatenate([old.centers, new.centers]),
                     np.concatenate([old.axes, new.axes]),
                     np.concatenate([old.scales, new.scales]))
        return World.build(self.world.vessel, both)

    def _replanner_for(self, target: np.ndarray) -> Replanner:
        """A re-planner toward ``target`` on the lattice of the vessel alone (built once)."""
        if self._vessel_planner is None:
            self._vessel_planner = GlobalPlanner.build(self.world.vessel_only, self.loop.spacing,
                                                       endpoints=(self.scene.start, self.target))
        return Replanner(self.world, target, self.loop.spacing, window=self.loop.replan_window,
                         full_every=self.loop.full_replan_every, planner=self._vessel_planner)

    # --- the global layer -------------------------------------------------------------------

    def _path(self, position: np.ndarray, world: World, plan, replanner) -> np.ndarray:
        """A guide from ``position`` with this plan or re-planner."""
        if replanner is not None:
            known = self.loop.known_world(world)
            return replanner.replan(position, cells=known.cells, world=known)
        return plan.replan(position)

    def _change(self, frame: Frame) -> Optional[tuple]:
        """What a frame's cells and target change, planned but not committed: ``(world,
        target, plan, replanner, path)``, or None when nothing changes.

        Raises
        ------
        PlanningError, SceneError
            A target that is no feasible centre or cannot be reached, bad cells.
        """
        world = self._with_cells(frame.cells) if frame.cells else None
        retarget = frame.target is not None and not np.array_equal(frame.target, self.target)
        if world is None and not retarget:
            return None
        world = self.world if world is None else world
        target = frame.target if retarget else self.target
        if retarget and not bool(world.feasible(target[None])[0]):
            raise PlanningError("target: not a feasible robot centre (outside the vessel, "
                                "within 1 a of its wall or inside a known cell)")
        plan, replanner = self._plan, self._replanner
        if self.loop.global_map == "cells" and world is not self.world:
            # Cells the map did not hold: from now on the vessel's lattice, re-planned among
            # the known cells (a new re-planner only for a new target).
            if replanner is None or retarget:
                replanner = self._replanner_for(target)
        elif retarget:
            if replanner is not None:
                replanner = self._replanner_for(target)
            else:
                plan = self._planner.plan(self.scene.start, target, guide=True,
                                          lookahead=self.loop.lookahead)
        path = self._path(frame.position, world, plan, replanner)
        return world, target, plan, replanner, path

    # --- one frame --------------------------------------------------------------------------

    def _known_flow(self, frame: Frame) -> np.ndarray:
        if frame.flow is not None:
            return frame.flow
        knowledge = self.loop.flow_knowledge
        if knowledge == "estimated":
            return self.estimator.flow()[0]
        if knowledge == "none":
            return np.zeros(3)
        return self.sim.flow_velocity(frame.position[None], frame.t)[0]

    def step(self, frame: Any) -> dict:
        """The command for one frame (a dict as decoded from JSON, or a :class:`Frame`).

        Returns
        -------
        dict
            ``t``; ``action`` [w1, w2] in the authors' frame of p (docs/method.md §1);
            ``turn`` [x, y, z], the world-frame turn w1 e1 + w2 e2 ⊥ p (length ≤ 1: 1 is a
            turn rate of w_max), to hold until the next frame; ``proxy`` [x, y, z];
            ``reached`` (within the success radius of the target); ``replanned``;
            ``compute_ms``.

        Raises
        ------
        FrameError
            A frame that cannot be used, and nothing of it is kept: malformed, ``t`` going
            back, a position outside the vessel or that the lattice cannot place, a target
            that cannot be reached, bad cells.
        """
        started = _clock.perf_counter()
        f = frame if isinstance(frame, Frame) else parse_frame(frame)
        if self._last is not None and f.t < self._last.t:
            raise FrameError(f"t: must not go back in time ({f.t:g} after {self._last.t:g})")
        if not bool(self.world.vessel.inside(f.position[None])[0]):
            raise FrameError("position: outside the vessel")
        try:
            change = self._change(f)
        except (PlanningError, SceneError) as exc:
            raise FrameError(str(exc)) from None
        path = None
        if change is not None:
            world, target, plan, replanner, path = change
            if world is not self.world:
                self.world = world
                self.sim.world = world
            if not np.array_equal(target, self.target):
                self.ctrl.reset()  # a new leg: no frame carried over
            self.target, self._plan, self._replanner = target, plan, replanner
            self._waypoints = None
        elif self._waypoints is None:  # the first frame
            try:
                path = self._path(f.position, self.world, self._plan, self._replanner)
            except PlanningError as exc:
                raise FrameError(f"position: {exc}") from None
        replanned = path is not None
        if path is not None:
            self._waypoints = self.loop.proxies(self.loop.known_world(self.world), path)
            self.replans += 1
        wp = self._waypoints
        position = f.position
        proxy = wp.update(position)
        reached = float(np.linalg.norm(position - self.target)) <= self.loop.success_radius
        # (The first frame always plans, so frame 0 never asks for a periodic re-plan.)
        if not replanned and not reached and self.loop.replan_due(
                wp, self.frames, self.loop.replan_every or 0):
            try:  # a position the lattice cannot place keeps the old guide
                wp.replace_path(self._path(position, self.world, self._plan, self._replanner))
                proxy = wp.update(position)
                self.replans += 1
                replanned = True
            except PlanningError:
                pass
        if self._last is not None:
            self.estimator.flew(self._last.t, f.t, self._last.orientation[None],
                                f.orientation[None])
        self.estimator.measure(f.t, position[None])
        flow = self._known_flow(f)
        turn = self.ctrl.turns(position[None], f.orientation[None], proxy[None],
                               flow=flow[None])[0]
        a1, a2 = local_frame(f.orientation[None])
        self._last = f
        self.frames += 1
        return {"t": f.t, "action": [float(turn @ a1[0]), float(turn @ a2[0])],
                "turn": [float(v) for v in turn], "proxy": [float(v) for v in proxy],
                "reached": reached, "replanned": replanned,
                "compute_ms": 1e3 * (_clock.perf_counter() - started)}
