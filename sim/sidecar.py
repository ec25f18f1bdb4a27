"""CrossInstruct's simulator sidecar: Meta-World v3 (MuJoCo, gymnasium API) behind a line-delimited
JSON protocol on stdin/stdout (sim/PROTOCOL.md). The Rust side (server/refine/src/sidecar.rs) spawns
it, bounds every call in time and kills it when it misbehaves.

One request per line, one answer per line, in order. The only thing ever written to the real
standard output is protocol lines: the libraries' own prints are sent to stderr, which the client
keeps as the diagnostic tail of an error.
"""
from __future__ import annotations

import base64
import io
import json
import os
import sys
import traceback

os.environ.setdefault("MUJOCO_GL", "egl")

PROTOCOL = 1
# MuJoCo's corner cameras look at the table from four sides; behindGripper and topview hide the hand
# behind the arm. corner4 + corner is a wide baseline (about 94 degrees) with the table in both.
DEFAULT_CAMERAS = ["corner4", "corner"]
# OpenGL camera axes (x right, y up, looking down -z) to OpenCV's (x right, y down, z forward).
GL_FROM_CV = [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]]


class RequestError(Exception):
    """A request the sidecar cannot serve; the answer says why and the sidecar stays up."""


def _protocol_out():
    """The real stdout, kept for protocol lines; fd 1 then points at stderr for everything else."""
    fd = os.dup(1)
    os.dup2(2, 1)
    sys.stdout = sys.stderr
    return os.fdopen(fd, "w", encoding="utf-8", buffering=1)


def _floats(xs):
    return [float(x) for x in xs]


class Simulator:
    def __init__(self):
        import metaworld  # noqa: F401  (fail at start-up, not at the first reset, when it is missing)

        self._benchmarks = {}
        self.env = None
        self.task = None
        self.renderer = None
        self.size = None
        self.steps = 0
        self.max_steps = 0

    # -- environments ------------------------------------------------------------------------
    def tasks(self):
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        return sorted(ALL_V3_ENVIRONMENTS)

    def _mt1(self, task, block):
        import metaworld

        key = (task, block)
        if key not in self._benchmarks:
            self._benchmarks[key] = metaworld.MT1(task, seed=block)
        return self._benchmarks[key]

    def reset(self, task, seed, cameras, size):
        import mujoco
        from metaworld.env_dict import ALL_V3_ENVIRONMENTS

        if task not in ALL_V3_ENVIRONMENTS:
            raise RequestError(f"unknown Meta-World v3 task {task!r} (e.g. shelf-place-v3, sweep-into-v3)")
        if not isinstance(seed, int) or seed < 0:
            raise RequestError(f"seed must be a non-negative integer, not {seed!r}")
        # Seed s is train layout s % 50 of MT1(task, seed = s // 50): a layout is fixed by its seed, so a
        # reset reproduces the same scene bit for bit however many episodes ran before.
        mt = self._mt1(task, seed // 50)
        if self.task != task:
            self.close_env()
            self.env = mt.train_classes[task]()
            self.task = task
        self.env.set_task(mt.train_tasks[seed % 50])
        obs, _ = self.env.reset()
        u = self.env.unwrapped
        # reset_model() moves the goal site after its last forward pass: recompute positions (no
        # dynamics) so the renders and the reported goal agree with the first step.
        mujoco.mj_kinematics(u.model, u.data)
        mujoco.mj_comPos(u.model, u.data)
        mujoco.mj_camlight(u.model, u.data)
        self.steps = 0
        self.max_steps = int(getattr(u, "max_path_length", 500))
        views = [self._view(cam, size) for cam in cameras]
        off = [a - b for a, b in zip(u.tcp_center, u.data.mocap_pos[0])]
        lo = [a + o for a, o in zip(u.mocap_low, off)]
        hi = [a + o for a, o in zip(u.mocap_high, off)]
        return {"observation": self._observation(obs), "views": views,
                "workspace": {"min": _floats(lo), "max": _floats(hi)}, "max_steps": self.max_steps}

    def step(self, action):
        import numpy as np

        if self.env is None:
            raise RequestError("step before reset: send reset {task, seed} first")
        if not isinstance(action, list) or len(action) != 4:
            raise RequestError("action must be 4 numbers: [dx, dy, dz, grip] in [-1, 1]")
        try:
            a = np.clip(np.asarray(action, dtype=float), -1.0, 1.0)
        except (TypeError, ValueError):
            raise RequestError("action must be 4 numbers: [dx, dy, dz, grip] in [-1, 1]") from None
        if not np.all(np.isfinite(a)):
            raise RequestError("action has a NaN or infinite component")
        if self.steps >= self.max_steps:
            raise RequestError(f"the episode is over ({self.max_steps} steps): reset first")
        obs, reward, _terminated, truncated, info = self.env.step(a)
        self.steps += 1
        return {"observation": self._observation(obs), "reward": float(reward),
                "success": bool(info.get("success", 0.0) > 0.5),
                "truncated": bool(truncated) or self.steps >= self.max_steps}

    def _observation(self, obs):
        u = self.env.unwrapped
        return {"vector": _floats(obs), "tcp": _floats(u.tcp_center), "goal": _floats(u._target_pos)}

    # -- cameras -----------------------------------------------------------------------------
    def _view(self, cam, size):
        import mujoco
        import numpy as np
        from PIL import Image

        u = self.env.unwrapped
        m, d = u.model, u.data
        cid = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, cam)
        if cid < 0:
            names = [mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_CAMERA, i) for i in range(m.ncam)]
            raise RequestError(f"no camera {cam!r}; this task's cameras: {', '.join(names)}")
        if self.renderer is None or self.size != size:
            self.close_renderer()
            self.renderer = mujoco.Renderer(m, size, size)
            self.size = size
        self.renderer.update_scene(d, camera=cid)
        img = self.renderer.render().copy()
        # world_from_camera in OpenGL axes: the columns of cam_xmat, the centre cam_xpos.
        R = np.asarray(d.cam_xmat[cid], float).reshape(3, 3)
        # Some of MuJoCo's cameras have their up axis pointing down in the world, so their pictures
        # come out upside down; publish those turned by 180 degrees, with the camera frame turned
        # about its optical axis to match (x -> -x, y -> -y). The principal point sits at the
        # image centre, so the turned image is an ordinary pinhole camera.
        if R[2, 1] < 0:
            img = img[::-1, ::-1].copy()
            R = R @ np.diag([-1.0, -1.0, 1.0])
        R = R @ np.asarray(GL_FROM_CV)
        T = np.eye(4)
        T[:3, :3] = R
        T[:3, 3] = d.cam_xpos[cid]
        fovy = float(m.cam_fovy[cid])
        f = 0.5 * size / np.tan(np.deg2rad(fovy) / 2)
        c = (size - 1) / 2.0
        png = io.BytesIO()
        Image.fromarray(img).save(png, format="PNG")
        calibration = {"width": size, "height": size, "fx": float(f), "fy": float(f), "cx": c, "cy": c,
                       "world_from_camera": [_floats(row) for row in T], "convention": "opencv"}
        return {"camera": cam, "calibration": calibration,
                "png": base64.b64encode(png.getvalue()).decode("ascii")}

    # -- shutdown ----------------------------------------------------------------------------
    def close_renderer(self):
        if self.renderer is not None:
            try:
                self.renderer.close()
            except Exception:
                pass
            self.renderer = None

    def close_env(self):
        self.close_renderer()
        if self.env is not None:
            try:
                self.env.close()
            except Exception:
                pass
            self.env = None
            self.task = None


def serve(out):
    sim = Simulator()
    for line in sys.stdin:
        line = line.strip()
        if not line:
            continue
        try:
            req = json.loads(line)
            if not isinstance(req, dict):
                raise RequestError("a request is a JSON object with an \"op\"")
            op = req.get("op")
            if op == "hello":
                answer = {"protocol": PROTOCOL, "engine": _versions(), "tasks": sim.tasks()}
            elif op == "reset":
                cameras = req.get("cameras", DEFAULT_CAMERAS)
                size = req.get("size", 480)
                if not isinstance(cameras, list) or not all(isinstance(c, str) for c in cameras):
                    raise RequestError("cameras must be a list of camera names")
                if not isinstance(size, int) or not 16 <= size <= 2048:
                    raise RequestError("size must be an integer from 16 to 2048 (pixels)")
                answer = sim.reset(req.get("task"), req.get("seed"), cameras, size)
            elif op == "step":
                answer = sim.step(req.get("action"))
            elif op == "close":
                sim.close_env()
                out.write(json.dumps({"ok": True}) + "\n")
                return
            else:
                raise RequestError(f"unknown op {op!r}: hello, reset, step or close")
            answer["ok"] = True
        except json.JSONDecodeError as e:
            answer = {"ok": False, "error": f"not a JSON line: {e}"}
        except RequestError as e:
            answer = {"ok": False, "error": str(e)}
        except Exception as e:  # the simulator itself failed: say what, keep serving
            traceback.print_exc(file=sys.stderr)
            answer = {"ok": False, "error": f"simulator error: {type(e).__name__}: {e}"}
        out.write(json.dumps(answer, allow_nan=False) + "\n")
    sim.close_env()


def _versions():
    import importlib.metadata as md

    out = {}
    for name in ("metaworld", "mujoco", "gymnasium"):
        try:
            out[name] = md.version(name)
        except md.PackageNotFoundError:
            out[name] = None
    return out


if __name__ == "__main__":
    serve(_protocol_out())
