"""XLA CPU flags, set before JAX starts (imported by ``jaxdig/__init__``,
so every ``import jaxdig...`` runs it first; it never imports JAX).

"""
import os
import sys


# Eigen's thread pool costs more than it gives on the small arrays of one
# packing; one host device per core serves the ``cores`` strategies. (In one
# process the host devices were measured to run one after the other, and a
# one-lane loop runs on one core whatever the flags: ``run(workers=2)`` puts
# a process on each core.)
# These flags only take effect if jaxdig is imported before JAX starts; set
# JAXDIG_XLA_FLAGS=0 to leave XLA_FLAGS alone.
CPU_FLAGS = ("--xla_cpu_multi_thread_eigen=false",)
if "jax" not in sys.modules and os.environ.get("JAXDIG_XLA_FLAGS", "1") != "0":
    flags = os.environ.get("XLA_FLAGS", "")
    extra = [f for f in CPU_FLAGS if f.split("=")[0] not in flags]
    if "xla_force_host_platform_device_count" not in flags:
        extra.append(f"--xla_force_host_platform_device_count={os.cpu_count() or 1}")
    os.environ["XLA_FLAGS"] = " ".join([flags] + extra).strip()

