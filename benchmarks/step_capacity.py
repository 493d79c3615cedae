"""One damped-Verlet step on paper-0.762 against the neighbour slots per
grain K, all variants compiled in one process and timed alternately (the
minimum over 8 rounds of 3,000 steps), on the dense list (``[N, K]`` slots,
every pair twice). If the step's cost were set by the work per slot it would
grow with K; if by fixed per-kernel costs it would not (``step_layout.py``
tells the two apart). Timings on this shared machine vary by up to 1.8x from
one process to the next, so only compare within one run. Prints its rows;
writes no results file.

    python benchmarks/step_capacity.py
"""
import numpy as np, time, jaxdig, jax, jax.numpy as jnp
from jaxdig import preset
from jaxdig.physics import make_model, params_from_scene, allocate_neighbors, Bodies
from jaxdig.relax import damped_verlet
sc=preset('paper-0.762').replace({'numerics.neighbor_format': 'dense'}); pk=jaxdig.make_packings(sc,1)  # K: dense slots per grain
m=make_model(sc); p=params_from_scene(sc); rl=damped_verlet(m)
pos=jnp.array(pk.positions[0]); dia=jnp.array(pk.diameters[0]); X=jnp.array(pk.digger_position[0])
b=Bodies(pos,jnp.zeros_like(pos)+1e-3,dia,X+jnp.array([0.3,0.0]),jnp.zeros(2))
S=3000; fns={}
for K in [10,12,13,16]:
    idx=allocate_neighbors(m,pos,K).idx
    dyn=rl.init(b,idx,p)
    fns[K]=(jax.jit(lambda d, idx=idx: jax.lax.fori_loop(0,S,lambda i,d: rl.step(d, dia, idx, p), d)), dyn)
    jax.block_until_ready(fns[K][0](dyn))
res={K:[] for K in fns}
for rep in range(8):
    for K,(g,d) in fns.items():
        t=time.time(); jax.block_until_ready(g(d)); res[K].append((time.time()-t)/S*1e6)
for K in res: print(f"K={K}: min {min(res[K]):.1f} us, median {np.median(res[K]):.1f} us per step")
