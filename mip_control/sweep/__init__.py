"""``mip sweep``: Monte Carlo, region of attraction and push maps on the vectorised closed
loop of N robots (:mod:`mip_sim.closed_loop`), run on Dask (:mod:`.runner`); plans in :mod:`.plan`,
summaries, tables and figures in :mod:`.report`, the command in :mod:`.command`."""
