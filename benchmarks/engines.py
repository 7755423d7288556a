"""Choose the rigid-body engine by measurement: four JAX engines on two 7-DOF Pandas.

    taskset -c 1 env XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \\
        python benchmarks/engines.py          # about 14 min on one core

Candidates, each given the same ``mujoco.MjModel`` of ``docs/cells/panda_pair.xml``:

* ``dajax``: ``dajax.model.rigid_body`` (CRBA and RNEA in plain JAX, over the tree that
  ``dajax.model.body_tree`` reads from the model);
* ``mjx``: MuJoCo XLA (``mujoco-mjx``, its JAX implementation);
* ``jaxsim``: reads SDF or URDF only; its URDF path needs Gazebo's ``gz sdf`` executable,
  so it is given an SDF that this script writes from the same tree;
* ``adam``: ``adam-robotics``, from the MjModel; it needs one root body (the two arms are
  put under the table) and reads no sites (the tool Jacobian is the hand's, shifted).

Measured for each, in float64: the largest |engine - MuJoCo| of M(q), ``qfrc_bias`` and the
two tool-site Jacobians over 20 random states; the first call (trace and compile) and the
median run time of one 3 s rollout (dt = 1 ms, semi-implicit Euler, joint-space PD toward a
fixed target plus gravity compensation, q'' = M^-1 (tau - bias), by ``lax.scan``) and of
``jax.value_and_grad`` of its cost with respect to the PD gains; whether float32 works (in a
fresh process with x64 off); what it adds to an environment that has ``dajax[test]``
(packages and their size on disk) and what it pins. A candidate not installed is reported as
such. Prints a Markdown table and writes it to ``docs/snippets/engines_table.md``, which docs/concepts/model_files.md includes.
"""

from __future__ import annotations

import datetime
import importlib.metadata as metadata
import json
import os
import platform
import re
import subprocess
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

ROOT = Path(__file__).resolve().parents[1]
CELL = ROOT / "docs" / "cells" / "panda_pair.xml"
OUT = ROOT / "docs" / "snippets" / "engines_table.md"  # (docs/concepts/model_files.md has it)
SITES = ("a_tool", "b_tool")
PACKAGES = {"dajax": None, "mjx": "mujoco-mjx", "jaxsim": "jaxsim", "adam": "adam-robotics"}
DT, STEPS, N_STATES = 1e-3, 3000, 20
TIMEOUT = 300.0  # [s] per candidate (adam-robotics needs more for its gradient)


# ---------------------------------------------------------------- the candidates' adapters
# Each returns (dynamics(q, qd) -> (M, bias), gravity(q) -> g, jacobian(q, site) -> (6, nv)),
# in MuJoCo's dof order and mj_jacSite's layout.


def _dajax(model):
    from dajax.model import rigid_body as rb
    from dajax.model.body_tree import tree_from_mujoco

    tree = tree_from_mujoco(model)

    def dynamics(q, qd):
        kin = rb.kinematics(tree, q)
        return rb.mass_matrix(tree, kin), rb.bias_forces(tree, kin, qd)

    return (
        dynamics,
        lambda q: rb.bias_forces(tree, rb.kinematics(tree, q), q * 0),
        lambda q, site: rb.site_jacobian(tree, rb.kinematics(tree, q), site),
    )


def _mjx(model):
    import jax.numpy as jnp
    from mujoco import mjx

    mx = mjx.put_model(model, impl="jax")
    data = mjx.make_data(mx)

    def state(q, qd, inertia=True):
        d = mjx.kinematics(mx, data.replace(qpos=q, qvel=qd))
        d = mjx.com_pos(mx, d)
        d = mjx.crb(mx, d) if inertia else d
        return mjx.rne(mx, mjx.com_vel(mx, d))

    def jacobian(q, site):
        s = model.site(site).id
        d = mjx.com_pos(mx, mjx.kinematics(mx, data.replace(qpos=q)))
        jacp, jacr = mjx.jac(mx, d, d.site_xpos[s], model.site_bodyid[s])
        return jnp.concatenate([jacp.T, jacr.T])  # mjx.jac gives (nv, 3) each

    def dynamics(q, qd):
        d = state(q, qd)
        return mjx.full_m(mx, d), d.qfrc_bias

    return dynamics, lambda q: state(q, q * 0, inertia=False).qfrc_bias, jacobian


def _vec(x) -> str:
    return " ".join(repr(float(a)) for a in x)


def _rpy(R) -> str:
    """SDF's roll-pitch-yaw of R = Rz(yaw) Ry(pitch) Rx(roll)."""
    R = np.asarray(R)
    pitch = np.arcsin(-np.clip(R[2, 0], -1, 1))
    return _vec((np.arctan2(R[2, 1], R[2, 2]), pitch, np.arctan2(R[1, 0], R[0, 0])))


def panda_sdf(model) -> str:
    """SDF 1.7 of a hinge tree read from ``model``: link poses in the model frame at q = 0,
    each joint at its child's origin, sites as frames. jaxsim drops massless links and wants
    one joint to the world, so massless leaves are left out and extra roots hang from the
    first."""
    from dajax.model import rigid_body as rb
    from dajax.model.body_tree import read_tree

    tree = read_tree(model)  # (MuJoCo's bodies as they are: the SDF names each)
    kin = rb.kinematics(tree, np.zeros(tree.nv))
    xpos, xmat = np.asarray(kin.xpos), np.asarray(kin.xmat)
    names = [model.body(b).name for b in range(1, model.nbody)]
    keep = [i for i in range(len(names)) if tree.mass[i] > 0]
    roots = [i for i in keep if tree.parent[i] < 0]
    out = ['<sdf version="1.7"><model name="cell">']
    for i in keep:
        p, d = tree.parent[i], tree.body_dof[i]
        assert not np.any(tree.anchor[i]) and (p < 0 or p in keep)
        I = np.asarray(tree.inertia[i])
        inertia = "".join(
            f"<i{a}{b}>{float(I['xyz'.index(a), 'xyz'.index(b)])!r}</i{a}{b}>"
            for a, b in ("xx", "xy", "xz", "yy", "yz", "zz")
        )
        out.append(
            f'<link name="{names[i]}"><pose>{_vec(xpos[i])} {_rpy(xmat[i])}</pose><inertial>'
            f"<pose>{_vec(tree.com[i])} 0 0 0</pose><mass>{float(tree.mass[i])!r}</mass>"
            f"<inertia>{inertia}</inertia></inertial></link>"
        )
        parent = ("world" if i == roots[0] else names[roots[0]]) if p < 0 else names[p]
        kind, name, axis = "fixed", f"{names[i]}_weld", "0 0 1"
        if d >= 0:
            kind, name, axis = "revolute", tree.joint_names[d], _vec(tree.axis[i])
        out.append(
            f'<joint name="{name}" type="{kind}"><parent>{parent}</parent><child>{names[i]}'
            f"</child><axis><xyz>{axis}</xyz></axis></joint>"
        )
    for s, site in enumerate(tree.site_names):
        body = names[tree.site_body[s]]
        out.append(
            f'<frame name="{site}" attached_to="{body}"><pose relative_to="{body}">'
            f"{_vec(tree.site_pos[s])} {_rpy(tree.site_rot[s])}</pose></frame>"
        )
    return "\n".join(out + ["</model></sdf>"])


def _jaxsim(model):
    import jax.numpy as jnp
    import jaxsim.api as js

    sim = js.model.JaxSimModel.build_from_model_description(
        panda_sdf(model), is_urdf=False, gravity=-float(model.opt.gravity[2])
    )
    names = [model.joint(j).name for j in range(model.njnt)]
    order = jnp.array([sim.joint_names().index(n) for n in names])  # ours -> jaxsim's

    def data(q, qd):
        qs = jnp.zeros_like(q).at[order].set(q)
        qds = jnp.zeros_like(qd).at[order].set(qd)
        return js.data.JaxSimModelData.build(model=sim, joint_positions=qs, joint_velocities=qds)

    def dynamics(q, qd):
        d = data(q, qd)
        M = js.model.free_floating_mass_matrix(sim, d)[6:, 6:]
        return M[order][:, order], js.model.free_floating_bias_forces(sim, d)[6:][order]

    def gravity(q):
        return js.model.free_floating_gravity_forces(sim, data(q, q * 0))[6:][order]

    def jacobian(q, site):
        frame = js.frame.name_to_idx(sim, frame_name=site)
        return js.frame.jacobian(sim, data(q, q * 0), frame_index=frame)[:, 6:][:, order]

    return dynamics, gravity, jacobian


def _single_root(xml: str) -> str:
    """panda_pair.xml with both arms inside the table body (welded at the origin: the same
    dynamics), since adam wants one root."""
    head, rest = xml.split("</body>", 1)  # the table's body closes first
    return head + rest.replace("</worldbody>", "</body>\n  </worldbody>")


def _adam(model):
    import jax.numpy as jnp
    import mujoco
    from adam import Representations
    from adam.jax import KinDynComputations

    one_root = mujoco.MjModel.from_xml_string(_single_root(CELL.read_text()))
    g = jnp.concatenate([jnp.asarray(model.opt.gravity), jnp.zeros(3)])
    kd = KinDynComputations.from_mujoco_model(one_root, gravity=g)
    kd.set_frame_velocity_representation(Representations.MIXED_REPRESENTATION)
    H = jnp.eye(4)

    def jacobian(q, site):
        s = model.site(site).id
        body = model.body(model.site_bodyid[s]).name
        J = kd.jacobian(body, H, q)[:, 6:]
        T = kd.forward_kinematics(body, H, q)
        r = T[:3, :3] @ jnp.asarray(model.site_pos[s])  # hand origin -> site, world frame
        return jnp.concatenate([J[:3] + jnp.cross(J[3:].T, r).T, J[3:]])

    return (
        lambda q, qd: (kd.mass_matrix(H, q)[6:, 6:], kd.bias_force(H, q, jnp.zeros(6), qd)[6:]),
        lambda q: kd.gravity_term(H, q)[6:],
        jacobian,
    )


ADAPTERS = {"dajax": _dajax, "mjx": _mjx, "jaxsim": _jaxsim, "adam": _adam}


# ---------------------------------------------------------------- measurements


def _mujoco_reference(model, q, qd):
    import mujoco

    data = mujoco.MjData(model)
    data.qpos[:], data.qvel[:] = q, qd
    mujoco.mj_forward(model, data)
    M = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, M)
    jac = []
    for site in SITES:
        jacp, jacr = np.zeros((3, model.nv)), np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, jacr, model.site(site).id)
        jac.append(np.vstack([jacp, jacr]))
    return M, data.qfrc_bias.copy(), jac


def errors(model, engine) -> dict:
    """Largest |engine - MuJoCo| of M, bias and the tool Jacobians over N_STATES states."""
    import jax

    dynamics, _, jacobian = engine

    def f(q, qd):  # eager: adam's jit of these alone takes about a minute
        return jax.device_get((*dynamics(q, qd), [jacobian(q, s) for s in SITES]))

    rng = np.random.default_rng(0)
    worst = dict(M=0.0, bias=0.0, J=0.0)
    for _ in range(N_STATES):
        q, qd = rng.uniform(-np.pi, np.pi, model.nv), rng.uniform(-3, 3, model.nv)
        M, bias, J = f(jax.numpy.asarray(q), jax.numpy.asarray(qd))  # mjx wants jax arrays
        M_mj, bias_mj, J_mj = _mujoco_reference(model, q, qd)
        worst["M"] = max(worst["M"], float(np.max(np.abs(M - M_mj))))
        worst["bias"] = max(worst["bias"], float(np.max(np.abs(bias - bias_mj))))
        for a, b in zip(J, J_mj):
            worst["J"] = max(worst["J"], float(np.max(np.abs(a - b))))
    return worst


def rollout_functions(model, engine):
    """The jitted rollout (final state) and value_and_grad of its cost w.r.t. (Kp, Kd)."""
    import jax
    import jax.numpy as jnp

    dynamics, gravity, _ = engine
    home = jnp.array([0.0, -0.4, 0.0, -2.2, 0.0, 1.9, 0.8] * 2)[: model.nv]
    target = home + 0.3

    def simulate(gains):
        Kp, Kd = gains

        def step(state, _):
            q, qd = state
            M, bias = dynamics(q, qd)
            tau = Kp * (target - q) - Kd * qd + gravity(q)
            qd = qd + DT * jnp.linalg.solve(M, tau - bias)  # semi-implicit Euler
            q = q + DT * qd
            return (q, qd), jnp.sum((q - target) ** 2)

        (q, qd), errors = jax.lax.scan(step, (home, jnp.zeros_like(home)), None, STEPS)
        return q, qd, DT * jnp.sum(errors)

    def cost(gains):
        q, qd, tracking = simulate(gains)
        return tracking + 0.01 * jnp.sum(qd**2)

    gains = (jnp.full(model.nv, 60.0), jnp.full(model.nv, 6.0))
    return jax.jit(simulate), jax.jit(jax.value_and_grad(cost)), gains


def weight(package: str) -> tuple[int, float, str]:
    """(packages it adds beyond dajax[test]'s, their size on disk in MB, its pins)."""
    from packaging.requirements import Requirement

    def closure(name, extras=()):
        seen, todo = set(), [(name, tuple(extras))]
        while todo:
            name, extras = todo.pop()
            key = re.sub(r"[-_.]+", "-", name).lower()
            if key in seen:
                continue
            seen.add(key)
            try:
                requires = metadata.requires(name) or []
            except metadata.PackageNotFoundError:
                continue
            for line in requires:
                req = Requirement(line)
                envs = [{"extra": e} for e in extras] + [{"extra": ""}]
                if req.marker is None or any(req.marker.evaluate(e) for e in envs):
                    todo.append((req.name, tuple(req.extras)))
        return seen

    added = closure(package) - closure("dajax", ("test", "dev"))
    size = 0
    for name in added:
        files = metadata.distribution(name).files or []
        size += sum(f.locate().stat().st_size for f in files if f.locate().is_file())
    pins = []
    for line in metadata.requires(package) or []:
        req = Requirement(line)
        jax_extra = req.marker is not None and req.marker.evaluate({"extra": "jax"})
        if re.fullmatch(r"jax|jaxlib|mujoco.*", req.name) and req.specifier:
            if req.marker is None or (jax_extra and not req.marker.evaluate({"extra": ""})):
                pins.append(f"{req.name}{req.specifier}" + (" [jax]" if req.marker else ""))
    return len(added), size / 1e6, "; ".join(pins) or "none"


def float32_check(name: str) -> None:
    """Run in a fresh process with x64 off: print the dtype of M and its relative error."""
    import jax.numpy as jnp
    import mujoco

    model = mujoco.MjModel.from_xml_path(str(CELL))
    dynamics, _, _ = ADAPTERS[name](model)
    q = np.random.default_rng(1).uniform(-2, 2, model.nv)
    M, bias = dynamics(jnp.asarray(q, jnp.float32), jnp.zeros(model.nv, jnp.float32))
    M_mj, bias_mj, _ = _mujoco_reference(model, q, np.zeros(model.nv))
    rel = max(
        np.max(np.abs(M - M_mj)) / np.max(np.abs(M_mj)),
        np.max(np.abs(bias - bias_mj)) / np.max(np.abs(bias_mj)),
    )
    print(f"FLOAT32 {M.dtype} {bias.dtype} {rel:.1e}")


def _float32(name: str) -> str:
    env = dict(os.environ, JAX_ENABLE_X64="0")
    try:
        run = subprocess.run(
            [sys.executable, __file__, "--float32", name],
            env=env,
            capture_output=True,
            text=True,
            timeout=TIMEOUT,
        )
    except subprocess.TimeoutExpired:
        return f"not done in {TIMEOUT} s"

    found = re.search(r"FLOAT32 (\S+) (\S+) (\S+)", run.stdout)
    if not found:
        return "fails: " + (run.stderr.strip().splitlines() or ["?"])[-1][:80]
    ok = found[1] == found[2] == "float32"
    return f"{'yes' if ok else 'no (' + found[1] + ')'}, rel. err {found[3]}"


def _version(package):
    try:
        return metadata.version(package)
    except metadata.PackageNotFoundError:
        return None


def measure_stages(name: str) -> None:
    """Run in a fresh process: print the row as it grows, one ``ROW {json}`` line a stage."""
    import jax
    import mujoco
    from _timing import first_call, median_time

    jax.config.update("jax_enable_x64", True)
    model = mujoco.MjModel.from_xml_path(str(CELL))
    row = {}

    def report(**values):
        row.update(values)
        print("ROW " + json.dumps(row), flush=True)

    engine = ADAPTERS[name](model)
    report(**errors(model, engine))
    simulate, grad, gains = rollout_functions(model, engine)
    report(compile_roll=first_call(lambda: simulate(gains)))
    report(run_roll=median_time(lambda: simulate(gains), repeats=5))
    report(q_end=np.asarray(simulate(gains)[0]).tolist())
    report(compile_grad=first_call(lambda: grad(gains)))
    report(run_grad=median_time(lambda: grad(gains), repeats=3))


def measure(name: str) -> dict:
    """One candidate's row, measured in a fresh process of at most TIMEOUT s."""
    package = PACKAGES[name]
    row = dict(engine=name, version=_version(package or "dajax"))
    if row["version"] is None:
        return row | dict(note="not installed")
    cmd = [sys.executable, __file__, "--measure", name]
    try:
        run = subprocess.run(cmd, capture_output=True, text=True, timeout=TIMEOUT)
        out, err, stopped = run.stdout, run.stderr, False
    except subprocess.TimeoutExpired as exc:
        out, err, stopped = exc.stdout or "", exc.stderr or "", True
        out, err = (x.decode() if isinstance(x, bytes) else x for x in (out, err))
    rows = [json.loads(line[4:]) for line in out.splitlines() if line.startswith("ROW ")]
    row |= rows[-1] if rows else {}
    if stopped:
        row["stopped"] = f"stopped after {TIMEOUT} s"
    elif run.returncode != 0:
        row["stopped"] = "fails: " + (err.strip().splitlines() or ["?"])[-1][:100]
    row["float32"] = _float32(name)
    if package is None:
        row |= dict(deps="0 (in dajax)", pins="none")
    else:
        n, mb, pins = weight(package)
        row |= dict(deps=f"{n}, {mb:.0f} MB", pins=pins)
    return row


def table(rows) -> str:
    columns = dict(
        M="max err M",
        bias="max err bias",
        J="max err J",
        compile_roll="compile rollout [s]",
        run_roll="rollout [s]",
        compile_grad="compile grad [s]",
        run_grad="grad [s]",
    )
    head = ["engine", "version", *columns.values(), "float32", "adds (pkgs, disk)", "pins"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for r in rows:
        if "note" in r:
            lines.append(f"| {r['engine']} | {r['version']} | {r['note']} |" + " |" * 10)
            continue
        cells = [r["engine"], r["version"]]
        for key in columns:
            fmt = ".1e" if key in ("M", "bias", "J") else ".3f" if key.startswith("run") else ".1f"
            cells.append(format(r[key], fmt) if key in r else r.get("stopped", "-"))
        cells += [r["float32"], r["deps"], r["pins"]]
        lines.append("| " + " | ".join(str(c) for c in cells) + " |")
    return "\n".join(lines)


def main(argv=None):
    import argparse

    import jax
    import mujoco

    global TIMEOUT
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--engines", nargs="+", choices=list(ADAPTERS), default=list(ADAPTERS))
    parser.add_argument("--timeout", type=float, default=TIMEOUT, help="seconds per candidate")
    args = parser.parse_args(argv)
    TIMEOUT = args.timeout
    rows = []
    for name in args.engines:
        print(f"measuring {name} ...", flush=True)
        rows.append(measure(name))
    ends = [np.array(r["q_end"]) for r in rows if "q_end" in r]
    spread = max(float(np.max(np.abs(e - ends[0]))) for e in ends) if ends else float("nan")
    cpu = platform.processor() or platform.machine()
    try:
        cpu = re.search(r"model name\s*:\s*(.*)", Path("/proc/cpuinfo").read_text())[1]
    except (OSError, TypeError):
        pass
    md = "\n".join(
        [
            "<!-- Written by benchmarks/engines.py: run it again, do not edit by hand. -->",
            "",
            "Two 7-DOF Pandas of",
            "`docs/cells/panda_pair.xml` (nv = 14), float64. Errors: largest |engine - MuJoCo|",
            f"over {N_STATES} random states, of M(q) [kg m^2], `qfrc_bias` [N m] and the two",
            "tool-site Jacobians (`mj_jacSite`). Rollout: 3 s at dt = 1 ms (3000 semi-implicit",
            "Euler steps by `lax.scan`, PD toward a fixed target plus gravity compensation);",
            "grad: `jax.value_and_grad` of its cost w.r.t. the 28 PD gains. Compile: the first",
            "call (trace and compile); run: the median of 5 (rollout) or 3 (grad) calls after it.",
            "Final joint angles of the rollout agree across engines to",
            f"{spread:.1e} rad. A candidate stopped after {TIMEOUT} s shows how far it got.",
            "`adds`: packages it brings beyond `dajax[test,dev]`'s, and",
            "their size on disk; `pins`: its requirements on jax and mujoco.",
            "",
            f"Machine: {cpu}, pinned to one core (`taskset -c 1`, `XLA_FLAGS="
            f"{os.environ.get('XLA_FLAGS', '')}`); Python {platform.python_version()}, jax "
            f"{jax.__version__}, mujoco {mujoco.__version__}; {datetime.date.today()}.",
            "",
            table(rows),
            "",
        ]
    )
    print(md)
    OUT.write_text(md)


if __name__ == "__main__":
    if len(sys.argv) == 3 and sys.argv[1] == "--float32":
        float32_check(sys.argv[2])
    elif len(sys.argv) == 3 and sys.argv[1] == "--measure":
        measure_stages(sys.argv[2])
    else:
        main()
