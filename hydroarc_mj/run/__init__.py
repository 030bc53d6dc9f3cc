"""One closed-loop run: the reference motion, the compiled loop, :func:`~hydroarc_mj.run.simulate.simulate`,
the result and its metrics, the scenario (a run as data), the paper cases, and the one builder from a
scenario to a result (:mod:`~hydroarc_mj.run.build`). Imports only the layers below it."""
