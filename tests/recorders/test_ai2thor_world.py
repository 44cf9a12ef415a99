"""The AI2-THOR world: the real offline failure, the registry surface, the challenge settings,
and how resets and actions reach the controller.

The Unity build cannot run here. The offline tests call the real ``ai2thor`` Controller; the
reset/action tests drive the world with a scripted stand-in for the Unity process that records
the controller calls and answers with real ``ai2thor.server.Event`` objects built from a real
event's metadata.
"""

from __future__ import annotations

import copy
import importlib.util
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest

from recorders import registry
from recorders.ai2thor_world import Ai2ThorWorld, controller, episode_specs, probe, roomr, rooms
from recorders.protocol import World, WorldSettings
from splatr_data.errors import ConfigError, SimulatorUnavailableError
from splatr_data.types import Action, ActionKind, EpisodeSpec, StepBudget

SHARED = Path(__file__).resolve().parents[2] / ".." / "shared"
ROOMR_DIR = SHARED / "data" / "roomr" / "2023"
FIXTURE = SHARED / "fixtures" / "ai2thor" / "instance_segmentation_metadata.json"

ai2thor = pytest.importorskip("ai2thor")


def _offline_here() -> bool:
    return not controller.cached_builds() and not controller.host_resolves(controller.BUILD_HOST)


offline_only = pytest.mark.skipif(
    not _offline_here(), reason="an AI2-THOR build is cached or the build host is reachable"
)


# --- the offline failure -------------------------------------------------------------------


@offline_only
def test_reset_without_a_build_fails_fast_with_one_clear_line(monkeypatch):
    monkeypatch.delenv(controller.ENV_BUILD, raising=False)
    (spec,) = episode_specs("roomr:val:0", StepBudget(), data_dir=ROOMR_DIR)
    world = Ai2ThorWorld(WorldSettings())
    t0 = time.monotonic()
    with pytest.raises(SimulatorUnavailableError) as info:
        world.reset(spec, "walkthrough")
    assert time.monotonic() - t0 < 5.0
    msg = str(info.value)
    assert "\n" not in msg
    assert "network" in msg
    assert f"thor-Linux64-{controller.THOR_COMMIT_ID}" in msg and ".ai2thor/releases" in msg
    assert "--ai2thor-build PATH" in msg
    assert "Invalid commit_id" not in msg  # ai2thor's misleading wording is not passed on


@offline_only
def test_splatr_record_on_ai2thor_ends_with_the_message(tmp_path):
    import subprocess
    import sys

    if importlib.util.find_spec("splatr_pipeline.cli.record") is None:
        pytest.skip("splatr record is not in this build")
    env = {**os.environ, roomr.ENV_DATA_DIR: str(ROOMR_DIR), "HF_HUB_OFFLINE": "1"}
    env.pop(controller.ENV_BUILD, None)
    cmd = [sys.executable, "-m", "splatr_pipeline", "record", "--world", "ai2thor"]
    cmd += ["--episodes", "roomr:val:0", "--out", str(tmp_path / "ds")]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=60)
    elapsed = time.monotonic() - t0
    assert proc.returncode == 2, proc.stderr
    err_lines = [ln for ln in proc.stderr.splitlines() if ln.startswith("error:")]
    assert len(err_lines) == 1 and "--ai2thor-build PATH" in err_lines[0]
    assert "Traceback" not in proc.stderr
    assert elapsed < 5.0


@offline_only
def test_probe_is_fast_and_says_why():
    t0 = time.monotonic()
    ok, why = probe()
    assert time.monotonic() - t0 < 5.0
    assert ok is False and "\n" not in why and "build" in why


@pytest.mark.skipif(bool(controller.cached_builds()), reason="an AI2-THOR build is cached")
def test_a_hanging_resolver_does_not_hang_the_start(monkeypatch):
    import socket

    def hang(*args, **kwargs):
        time.sleep(3.0)
        raise OSError("no answer")

    monkeypatch.setattr(socket, "getaddrinfo", hang)
    monkeypatch.delenv(controller.ENV_BUILD, raising=False)
    t0 = time.monotonic()
    with pytest.raises(SimulatorUnavailableError) as info:
        controller.start_controller(controller.ControllerSettings())
    assert time.monotonic() - t0 < 5.0
    assert "within 2 s" in str(info.value) and "--ai2thor-build PATH" in str(info.value)


def test_missing_local_build_is_named(tmp_path):
    missing = tmp_path / "thor-Linux64-local" / "thor-Linux64-local"
    (spec,) = episode_specs("roomr:val:0", data_dir=ROOMR_DIR)
    world = Ai2ThorWorld(WorldSettings(), local_build=missing)
    with pytest.raises(SimulatorUnavailableError) as info:
        world.reset(spec, "walkthrough")
    assert str(missing) in str(info.value)
    ok, why = probe(local_build=missing)
    assert not ok and str(missing) in why


def test_unknown_platform_and_stage_are_config_errors():
    with pytest.raises(ConfigError):
        Ai2ThorWorld(WorldSettings(), platform="WebGL")


# --- registry surface and settings -------------------------------------------------------------


def test_registry_entry_resolves():
    entry = registry.get_world("ai2thor")
    assert entry.world_cls() is Ai2ThorWorld
    mod = entry.load()
    for fn in ("probe", "rooms", "episode_specs", "episode_spec"):
        assert callable(getattr(mod, fn))
    assert isinstance(Ai2ThorWorld(WorldSettings()), World)
    infos = rooms()
    assert len(infos) == 4 and all("__" in r.id_pattern for r in infos)


def test_controller_settings_are_the_challenges():
    cs = controller.ControllerSettings()
    kw = cs.controller_kwargs()
    assert kw["commit_id"] == "a9ccb07faf771377c9ff1615bfe7e0ad01968663"
    assert (kw["width"], kw["height"], kw["fieldOfView"]) == (224, 224, 90.0)
    assert (kw["gridSize"], kw["rotateStepDegrees"], kw["snapToGrid"]) == (0.25, 90.0, True)
    assert kw["quality"] == "Very Low"
    assert kw["renderDepthImage"] and kw["renderInstanceSegmentation"]
    assert cs.physics_kwargs() == {"actionSimulationSeconds": 0.26, "fixedDeltaTime": 0.02}
    assert controller.ControllerSettings(physics_determinism=False).physics_kwargs() == {}


def test_missing_build_error_detection():
    real = ValueError(
        "Invalid commit_id: a9ccb07f - no build exists for arch=Linux platforms=Linux64"
    )
    assert controller.is_missing_build_error(real)
    assert not controller.is_missing_build_error(ValueError("Quality X is invalid"))


# --- resets and actions through a scripted controller ---------------------------------------------


class ScriptedController:
    """Stands in for the Unity process: records calls, answers with real ai2thor Events."""

    def __init__(self, metadata: dict):
        self.metadata = metadata
        self.calls: list[tuple[str, dict]] = []
        self.last_event = None

    def _event(self, action: str):
        from ai2thor.server import Event

        md = copy.deepcopy(self.metadata)
        md.update(lastAction=action, lastActionSuccess=True, errorMessage="")
        ev = Event(md)
        h, w = md["screenHeight"], md["screenWidth"]
        ev.frame = np.full((h, w, 3), 128, dtype=np.uint8)
        ev.depth_frame = np.full((h, w), 2.5, dtype=np.float32)
        return ev

    def reset(self, scene: str):
        self.calls.append(("reset", {"scene": scene}))
        self.last_event = self._event("Initialize")
        return self.last_event

    def step(self, action: str, **kwargs):
        self.calls.append((action, kwargs))
        self.last_event = self._event(action)
        return self.last_event

    def stop(self):
        self.calls.append(("stop", {}))


@pytest.fixture()
def scripted():
    if not FIXTURE.is_file():
        pytest.skip("AI2-THOR fixture not in ../shared")
    md = json.loads(FIXTURE.read_text())
    objs = {o["objectType"]: o for o in md["objects"]}
    fridge, mug, apple = objs["Fridge"], objs["Mug"], objs["Apple"]

    def pose(o, dx=0.0):
        p = o["position"]
        return {
            "name": o["name"],
            "objectName": o["name"],
            "position": {"x": p["x"] + dx, "y": p["y"], "z": p["z"]},
            "rotation": dict(o["rotation"]),
        }

    raw = {
        "agent_position": {"x": 0.0, "y": 0.9, "z": -1.25},
        "agent_rotation": 240,
        "object_rearrangement_count": 2,
        "openable_data": [
            {
                "name": fridge["name"],
                "objectName": fridge["name"],
                "objectId": fridge["objectId"],
                "start_openness": 0.8,
                "target_openness": 0.1,
            }
        ],
        "starting_poses": [pose(mug, 0.5), pose(apple)],
        "target_poses": [pose(mug), pose(apple)],
        "position_diff_count": 1,
        "open_diff_count": 1,
        "pose_diff_energy": 1.0,
    }
    ep = roomr.RoomREpisode.from_raw("FloorPlan9", "val", 3, raw)
    spec = roomr.to_episode_spec(ep)
    fake = ScriptedController(md)
    world = Ai2ThorWorld(WorldSettings(), controller=fake)
    return world, fake, spec, ep, fridge


def test_walkthrough_reset_sets_target_state(scripted):
    world, fake, spec, ep, fridge = scripted
    spec = EpisodeSpec.from_dict(json.loads(json.dumps(spec.to_dict())))  # as stored on disk
    obs = world.reset(spec, "walkthrough")
    names = [c[0] for c in fake.calls]
    assert names == ["reset", "PausePhysicsAutoSim", "TeleportFull", "OpenObject", "SetObjectPoses"]
    assert fake.calls[0][1]["scene"] == "FloorPlan9"
    tp = fake.calls[2][1]
    assert tp["rotation"] == {"x": 0.0, "y": 270.0, "z": 0.0}  # 240 rounded to an axis
    assert tp["horizon"] == 0.0 and tp["standing"] and tp["forceAction"]
    op = fake.calls[3][1]
    assert op["objectId"] == fridge["objectId"] and op["openness"] == 0.1 and op["forceAction"]
    assert op["actionSimulationSeconds"] == 0.26
    sp = fake.calls[4][1]
    assert sp["objectPoses"] == [p.to_thor() for p in ep.target_poses]
    assert sp["skipMoveable"] and sp["forceRigidbodySleep"] and not sp["placeStationary"]
    assert obs.rgb.shape == (600, 600, 3) and obs.depth_m.dtype == np.float32
    assert np.linalg.det(obs.T_world_cam[:3, :3]) == pytest.approx(1.0)
    assert obs.intrinsics.fx == pytest.approx(300.0)
    assert len(world.object_states()) == 46
    assert world.held_object is None
    # no interaction during the walkthrough, as in the challenge
    fake.calls.clear()
    r = world.step(Action(ActionKind.PICKUP, x=0.5, y=0.5))
    assert not r.success and fake.calls == []


def test_unshuffle_reset_sets_start_state_and_maps_actions(scripted):
    world, fake, spec, ep, fridge = scripted
    world.reset(spec, "unshuffle")
    op = next(kw for name, kw in fake.calls if name == "OpenObject")
    assert op["openness"] == 0.8
    sp = next(kw for name, kw in fake.calls if name == "SetObjectPoses")
    assert sp["objectPoses"] == [p.to_thor() for p in ep.starting_poses]

    def last_call(action: Action):
        fake.calls.clear()
        result = world.step(action)
        return result, fake.calls

    r, calls = last_call(Action(ActionKind.MOVE_AHEAD))
    assert r.success and calls == [
        ("MoveAhead", {"actionSimulationSeconds": 0.26, "fixedDeltaTime": 0.02})
    ]
    _, calls = last_call(Action(ActionKind.ROTATE_LEFT))
    assert calls[0][0] == "RotateLeft" and calls[0][1]["degrees"] == 90.0
    _, calls = last_call(Action(ActionKind.LOOK_DOWN))
    assert calls[0][0] == "LookDown" and calls[0][1]["degrees"] == 30.0
    _, calls = last_call(Action(ActionKind.PICKUP, x=0.25, y=0.75))
    assert calls[0][0] == "PickupObject" and (calls[0][1]["x"], calls[0][1]["y"]) == (0.25, 0.75)
    _, calls = last_call(Action(ActionKind.OPEN, x=0.5, y=0.4, openness=0.6))
    assert calls[0][0] == "OpenObject" and calls[0][1]["openness"] == 0.6
    _, calls = last_call(Action(ActionKind.OPEN, x=0.5, y=0.4, openness=0.0))
    assert calls[0][0] == "CloseObject"
    r, calls = last_call(Action(ActionKind.PICKUP, x=1.5, y=0.5))
    assert not r.success and calls == []
    r, calls = last_call(Action(ActionKind.DROP))
    assert not r.success and calls == []  # nothing held
    _, calls = last_call(Action(ActionKind.DONE))
    assert calls == [("Done", {})]
    world.close()
    assert fake.calls[-1][0] == "stop"


class HoldingController(ScriptedController):
    """The scripted stand-in, plus a hand: pickups fill it, teleports out of it and puts empty
    it; ``GetInteractablePoses`` answers with ``interactable``."""

    def __init__(self, metadata: dict, holdable: dict, interactable: list[dict]):
        super().__init__(metadata)
        self.holdable = holdable
        self.interactable = interactable
        self.held: str | None = None

    def _event(self, action: str):
        ev = super()._event(action)
        if self.held is not None:
            ev.metadata["inventoryObjects"] = [
                {"objectId": self.held, "objectType": self.holdable["objectType"]}
            ]
        if action == "GetInteractablePoses":
            ev.metadata["actionReturn"] = self.interactable
        return ev

    def step(self, action: str, **kwargs):
        if action == "PickupObject":
            self.held = self.holdable["objectId"]
        elif (action == "TeleportObject" and "positions" in kwargs) or action == "PutObject":
            self.held = None
        return super().step(action, **kwargs)


def _agent_pose(md: dict, **change) -> dict:
    a = md["agent"]
    pose = {
        **a["position"],
        "rotation": a["rotation"]["y"],
        "standing": a["isStanding"],
        "horizon": a["cameraHorizon"],
    }
    return {**pose, **change}


def _holding_world(scripted, interactable):
    world, fake, spec, ep, _ = scripted
    mug = next(o for o in fake.metadata["objects"] if o["objectType"] == "Mug")
    hand = HoldingController(fake.metadata, mug, interactable)
    world = Ai2ThorWorld(WorldSettings(), controller=hand)
    world.reset(spec, "unshuffle")
    assert world.step(Action(ActionKind.PICKUP, x=0.5, y=0.5)).success
    assert world.held_object == mug["name"]
    hand.calls.clear()
    return world, hand, ep, mug


def test_snap_drop_at_a_snap_pose_teleports_to_the_goal(scripted):
    md = scripted[1].metadata
    world, hand, ep, mug = _holding_world(scripted, [_agent_pose(md, x=3.0), _agent_pose(md)])
    r = world.step(Action(ActionKind.DROP))
    assert r.success and world.held_object is None
    names = [c[0] for c in hand.calls]
    assert names[:4] == [
        "MakeObjectBreakable",
        "TeleportObject",
        "GetInteractablePoses",
        "PickupObject",
    ]
    snap = hand.calls[4]
    assert snap[0] == "TeleportObject" and snap[1]["makeUnbreakable"]
    goal = next(p for p in ep.target_poses if p.name == mug["name"])
    assert snap[1]["rotation"] == {
        "x": goal.rotation[0],
        "y": goal.rotation[1],
        "z": goal.rotation[2],
    }
    assert len(snap[1]["positions"]) == 27
    assert snap[1]["positions"][0] == {
        "x": goal.position[0],
        "y": goal.position[1],
        "z": goal.position[2],
    }


def test_snap_drop_elsewhere_puts_it_in_the_nearest_visible_receptacle(scripted):
    md = scripted[1].metadata
    world, hand, _, _ = _holding_world(scripted, [_agent_pose(md, rotation=180.0)])
    r = world.step(Action(ActionKind.DROP))
    assert not r.success and "put in" in r.message
    put = [kw for name, kw in hand.calls if name == "PutObject"]
    visible = sorted(
        (o for o in md["objects"] if o["visible"] and o["receptacle"]),
        key=lambda o: (o["distance"], o["objectId"]),
    )
    assert put[0]["objectId"] == visible[0]["objectId"]
    assert not any(name == "TeleportObject" and "positions" in kw for name, kw in hand.calls)
