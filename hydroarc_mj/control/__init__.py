"""What a controller is: the contract (:mod:`~hydroarc_mj.control.controller`: ``Measurement``,
``NominalModel``, ``Controller``, ``Kernel``), the nominal model controllers are built on, and the
registry that finds controllers by name. Imports only :mod:`hydroarc_mj.arm`."""
