"""The lanes loop stays vectorised: LLVM turns the loop over a chunk's runs into packed double arithmetic (AVX2's
ymm or AVX-512's zmm registers) only while it can prove that nothing the loop writes overlaps what it reads, and a
refactor can lose that silently (the numbers stay the same, the speed halves). Compiled in a fresh numba cache,
since a function loaded from the cache has no assembly to inspect."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow

CODE = """
import json, re
import numpy as np
from accplat import config, kernel, leaders, simulate
from accplat.config import Perturbation
for model in (dict(model="simple"), dict(model="general", tau=0.3, td=0.3, xi=0.75)):
    exp = config.resolve(dict(kind="single", model=dict(model, vehicles=4), numerics=dict(duration=1.0)), "v")
    _, a = leaders.square_wave(16.0, 1.0, 20.0, 0.01, 100)
    plats = [simulate.platoon(exp, perturbation=Perturbation(dx=float(d))) for d in np.linspace(0, 1, 40)]
    simulate.run_batch(plats, a, exp.numerics)
asm = "".join(kernel._lanes_chunk.inspect_asm().values())
ops = r"v(?:mul|add|sub|max|min|fmadd\\w*)pd"
print(json.dumps(dict(packed=len(re.findall(ops + r"\\s+[^\\n]*%[yz]mm", asm)),
                      scalar=len(re.findall(r"v(?:mul|add|sub)sd", asm)))))
"""


def _has_avx() -> bool:
    try:
        return " avx2 " in Path("/proc/cpuinfo").read_text() or " avx512f " in Path("/proc/cpuinfo").read_text()
    except OSError:
        return False


@pytest.mark.skipif(not _has_avx(), reason="no AVX2 or AVX-512 on this CPU: nothing packed to look for")
def test_the_lanes_loop_compiles_to_packed_double_arithmetic(tmp_path):
    r = subprocess.run([sys.executable, "-c", CODE], capture_output=True, text=True, timeout=600,
                       cwd=Path(__file__).resolve().parents[1],  # the tree under test (python -c imports from cwd)
                       env={"PATH": "/usr/bin:/bin", "NUMBA_CACHE_DIR": str(tmp_path), "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr
    counts = json.loads(r.stdout.strip().splitlines()[-1])
    # Vectorised, the eight lanes loops (four laws' commands, four actuator branches) hold about 300 packed
    # operations; with signed indices (numba's wraparound hides the access pattern) 48 are left (seen).
    assert counts["packed"] >= 100, counts


LAW_CODE = """
import json, re
from accplat import kernel, laws
out = {}
for (law, command), law_id in laws.KERNEL_ID.items():  # each command's lanes loop alone: a constant id, one arm
    name = law if command == "command" else f"{law}.{command}"
    u, f, i = kernel.numba.types.uint64, kernel.numba.types.float64, kernel.numba.types.int64
    a = f[::1]
    if law_id in laws.STATEFUL:  # a law with a state: its own loop, in a function the chunk calls
        src = (f"def one(lp, st, me, pme, front, ls, lsme, dt, speeds, sme, n_w, n_in, at):\\n"
               f"    _lanes_state_dispatch({law_id}, False, lp, st, me, pme, front, ls, lsme, dt, speeds, sme, n_w, "
               f"n_in, at)\\n")
        sig = (a, a, u, u, u, a, u, f, a, u, i, i, i)
    else:
        src = f"def one(lp, st, me, pme, front):\\n    _lanes_law({law_id}, lp, st, me, pme, front)\\n"
        sig = (a, a, u, u, u)
    ns = dict(_lanes_law=kernel._lanes_law, _lanes_state_dispatch=kernel._lanes_state_dispatch)
    exec(src, ns)
    fn = kernel.njit(**dict(kernel.JIT, cache=False))(ns["one"])
    fn.compile(sig)
    # the compiled function itself: its block up to the next symbol (the CPython wrapper, which calls the NRT)
    asm = fn.inspect_asm(sig).split("\\t.globl\\t")[1]
    assert asm.startswith("_ZN") and "cpython" not in asm.splitlines()[0], asm[:200]
    out[name] = dict(packed=len(re.findall(r"v(?:mul|add|sub|div|max|min|fmadd\\w*)pd\\s+[^\\n]*%[yz]mm", asm)),
                     calls=re.findall(r"\\bcall[lq]?\\s+([^\\n]*)", asm))
print(json.dumps(out))
"""


@pytest.mark.skipif(not _has_avx(), reason="no AVX2 or AVX-512 on this CPU: nothing packed to look for")
def test_every_laws_lanes_loop_is_vectorised_and_calls_nothing(tmp_path):
    """Each law's loop over the lanes (each of its commands: idm has two), compiled alone: packed double arithmetic
    and no call at all, so no libm function (tanh, pow, exp: scalar calls that keep LLVM from vectorising;
    accplat.elementary has its own)."""
    r = subprocess.run([sys.executable, "-c", LAW_CODE], capture_output=True, text=True, timeout=600,
                       cwd=Path(__file__).resolve().parents[1],
                       env={"PATH": "/usr/bin:/bin", "NUMBA_CACHE_DIR": str(tmp_path), "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr
    counts = json.loads(r.stdout.strip().splitlines()[-1])
    from accplat import laws

    assert set(counts) == set(laws.NAMES) | {"idm.command_integer_delta"}  # every law, and idm's second command
    for name, c in counts.items():
        assert c["calls"] == [], (name, c["calls"])
        assert c["packed"] >= 4, (name, c)


NOISE_CODE = """
import json, re
from accplat import kernel
import numba
f64, u = numba.types.float64[::1], numba.types.uint64
pieces = {
    "normals": ("def one(keys, st, out0, out1):\\n    _lanes_normals(7, 3, 1, keys, st, out0, out1)\\n",
                (numba.types.uint64[:, ::1], f64, u, u)),
    "link": ("def one(keys, lp, st, pme, nzme, front):\\n"
             "    _lanes_link(7, 3, True, keys, lp, st, pme, nzme, front)\\n",
             (numba.types.uint64[:, ::1], f64, f64, u, u, u)),
    "ou": ("def one(lp, st, e_at, z_at, q_at, pme):\\n    _lanes_ou(lp, st, e_at, z_at, q_at, pme)\\n",
           (f64, f64, u, u, u, u)),
}
for mode in ("MODE_INSTANT", "MODE_DELAY", "MODE_LAG", "MODE_LAG_NO_DELAY"):
    pieces[f"noisy actuator {mode}"] = (
        f"def one(lp, st, me, pme, za, zme):\\n"
        f"    _lanes_vehicle({mode}, True, False, True, 0.01, lp, st, me, pme, za, zme)\\n",
        (f64, f64, u, u, f64, u))
pieces["increments"] = ("def one(keys, za, nlp, q0, q1):\\n    _lanes_increments(7, 3, keys, za, nlp, q0, q1)\\n",
                        (numba.types.uint64[:, ::1], f64, f64, u, u))
out = {}
for name, (src, sig) in pieces.items():
    ns = dict(vars(kernel))
    exec(src, ns)
    fn = kernel.njit(**dict(kernel.JIT, cache=False))(ns["one"])
    fn.compile(sig)
    asm = fn.inspect_asm(sig).split("\\t.globl\\t")[1]
    # packed double arithmetic, or Philox's packed 32 x 32 -> 64 bit products
    ops = r"(?:v(?:mul|add|sub|div|max|min|sqrt|fmadd\\w*)pd|vpmuludq)"
    out[name] = dict(packed=len(re.findall(ops + r"\\s+[^\\n]*%[yz]mm", asm)),
                     calls=re.findall(r"\\bcall[lq]?\\s+([^\\n]*)", asm))
print(json.dumps(out))
"""


@pytest.mark.skipif(not _has_avx(), reason="no AVX2 or AVX-512 on this CPU: nothing packed to look for")
def test_the_noise_loops_are_vectorised_and_call_nothing(tmp_path):
    """The Gaussian deviates (Philox, Box-Muller through accplat.elementary's log and sincos), the lossy link, the
    OU errors and the actuator with acceleration noise, each loop over the lanes compiled alone: packed double
    arithmetic and no call at all (no libm in the time loop)."""
    r = subprocess.run([sys.executable, "-c", NOISE_CODE], capture_output=True, text=True, timeout=600,
                       cwd=Path(__file__).resolve().parents[1],
                       env={"PATH": "/usr/bin:/bin", "NUMBA_CACHE_DIR": str(tmp_path), "HOME": str(tmp_path)})
    assert r.returncode == 0, r.stderr
    counts = json.loads(r.stdout.strip().splitlines()[-1])
    for name, c in counts.items():
        assert c["calls"] == [], (name, c["calls"])
        assert c["packed"] >= 4, (name, c)
