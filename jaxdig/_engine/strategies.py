"""Strategies: how the lanes of an ensemble are laid out on the devices.

``vmap`` (all lanes in one batched loop), ``map`` (lanes one after another,
the host calling one compiled one-lane chunk for each lane, so one program
serves every ensemble size), ``cores`` (lanes split over the host's CPU
devices with ``shard_map``, each device running its share one after
another), ``cores-vmap`` (the same split, each device's share one vmapped
batch). Each compiled function is cached, so a scene compiles once per
strategy and batch shape.
"""

from __future__ import annotations

import functools

from jaxdig import _backend  # noqa: F401  (x64 and XLA flags before JAX starts)
import jax
import jax.numpy as jnp
import numpy as np

from jaxdig._engine.program import Program
from jaxdig._groups import default_strategy  # noqa: F401  (the rule lives with auto_workers)
from jaxdig._params import Params, params_from_scene
from jaxdig.scene import Scene
from jaxdig.status import Status

STRATEGIES = ("vmap", "map", "cores", "cores-vmap")


def stack(trees):
    return jax.tree_util.tree_map(lambda *xs: jnp.stack(xs), *trees)


def lane_params(scene: Scene, n: int) -> Params:
    p = params_from_scene(scene)
    return jax.tree_util.tree_map(lambda x: jnp.broadcast_to(x, (n,) + x.shape), p)


@functools.lru_cache(maxsize=32)
def one_lane(program: Program):
    """The jitted one-lane chunk: one program for every ensemble size."""
    return jax.jit(program.lane_chunk)


@jax.jit
def _take_lane(tree, r):
    return jax.tree_util.tree_map(lambda x: x[r], tree)


_stack_lanes = jax.jit(stack)


@functools.lru_cache(maxsize=32)
def compiled_chunk(program: Program, strategy: str, n_lanes: int, with_table: bool):
    """The jitted chunk for a strategy (cached: a scene compiles once per
    strategy and batch shape; ``map``, once per scene)."""
    chunk = program.chunk
    if strategy == "vmap":
        return jax.jit(chunk)
    def mapped(lanes, params, table):
        return jax.lax.map(lambda args: program.lane_chunk(*args), (lanes, params, table))

    if strategy == "map":
        # The host hands the compiled one-lane chunk each lane in turn, as
        # lax.map would on one device: the same per-lane program (measured:
        # every lane bit for bit as under lax.map), but compiled once for any
        # number of lanes (a program of the whole batch compiles again for
        # each ensemble size, ~13 s for tiny), at a few small dispatches per
        # lane and chunk.
        one = one_lane(program)

        def host_mapped(lanes, params, table):
            # (a missing push table, None, is an empty tree: it stays None)
            return _stack_lanes([one(*_take_lane((lanes, params, table), r))
                                 for r in range(n_lanes)])

        return host_mapped
    if strategy in ("cores", "cores-vmap"):
        # every host device runs its share of the lanes one after another;
        # the batch is padded with finished copies of lane 0 to a multiple of
        # the device count, so every lane runs the same program whatever the
        # ensemble size
        from jax.sharding import Mesh, NamedSharding, PartitionSpec as P
        try:
            from jax import shard_map
        except ImportError:  # older jax
            from jax.experimental.shard_map import shard_map
        devices = jax.devices()
        pad = (-n_lanes) % len(devices)
        spec = P("lanes")
        per_device = mapped if strategy == "cores" else chunk
        mesh = Mesh(np.array(devices), ("lanes",))
        sharded = shard_map(per_device, mesh=mesh,
                            in_specs=(spec, spec, spec if with_table else None), out_specs=spec)

        def padded(lanes, params, table):
            if pad:
                extend = lambda x: jnp.concatenate([x, jnp.repeat(x[:1], pad, axis=0)])
                done = jnp.concatenate([lanes.status, jnp.full(pad, Status.MAX_BUMPS, jnp.int32)])
                lanes = jax.tree_util.tree_map(extend, lanes)._replace(status=done)
                params = jax.tree_util.tree_map(extend, params)
                table = None if table is None else extend(table)
            out = sharded(lanes, params, table)
            return jax.tree_util.tree_map(lambda x: x[:n_lanes], out)

        # every chunk takes and gives the lanes replicated on the mesh (each
        # device slices out its share): the set-up's lanes are on no mesh,
        # and the first chunk's output, on the mesh, would be a new input
        # type and compile the program a second time (measured: two compiles
        # of ~12 s per run on tiny)
        everywhere = NamedSharding(mesh, P())
        jitted = jax.jit(padded, out_shardings=everywhere)

        def on_the_mesh(lanes, params, table):
            return jitted(jax.device_put(lanes, everywhere), params, table)

        on_the_mesh._cache_size = jitted._cache_size  # (tests: compiles)
        return on_the_mesh
    raise ValueError(f"strategy = {strategy!r}: must be one of {', '.join(STRATEGIES)}")


@functools.lru_cache(maxsize=16)
def compiled_init(program: Program):
    return jax.jit(jax.vmap(program.init_lane))
