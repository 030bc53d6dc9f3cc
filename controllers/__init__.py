"""hydroarc's built-in controllers, plugins of the contract in :mod:`hydroarc_mj.control.controller`.

Each registers through the entry-point group ``hydroarc.controllers`` (pyproject.toml), like any
third-party controller: ``independent`` (Yao et al. 2000 per joint), ``observer`` and ``overparam``
(the paper's coordinated ARCs), ``backstepping`` (their backstepping on the nominal model, nothing
adapted), ``pid`` (an industrial baseline). Build one by name with
:func:`hydroarc_mj.control.registry.make_controller`.
"""
