"""Milliseconds to compile one small eager operation under XLA:CPU flag sets (BENCHMARKS.md,
"XLA:CPU's legacy emitters in the tests"). Each set runs in a fresh process, compiling
``a * 2 + 1`` for 60 new shapes (120 compilations), XLA's optimisations off as in the tests.

    .venv/bin/python benchmarks/compile_speed.py
"""

import os
import subprocess
import sys

CHILD = """
import time, jax, jax.numpy as jnp
xs = [jnp.ones((i + 1, 3)) for i in range(60)]
jax.block_until_ready(xs)
t = time.perf_counter()
for a in xs:
    (a * 2 + 1).block_until_ready()
print(f"{(time.perf_counter() - t) / 120 * 1e3:.1f}")
"""

FLAGS = ["", "--xla_cpu_use_fusion_emitters=false",
         "--xla_cpu_use_fusion_emitters=false --xla_backend_optimization_level=0"]


def main() -> None:
    print(f"{'XLA_FLAGS':<72} ms per compilation")
    for flags in FLAGS:
        env = {k: v for k, v in os.environ.items() if k != "XLA_FLAGS"} | {"JAX_DISABLE_MOST_OPTIMIZATIONS": "true"}
        if flags:
            env["XLA_FLAGS"] = flags
        out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, check=True)
        print(f"{flags or '(none)':<72} {out.stdout.strip()}", flush=True)


if __name__ == "__main__":
    main()
