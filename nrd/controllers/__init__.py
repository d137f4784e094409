"""Controllers as the daemon sees them: the contract (:mod:`nrd.controllers.base`), the
``--controller`` table (:mod:`nrd.controllers.registry`) and one module per controller
(:mod:`~nrd.controllers.nr`, :mod:`~nrd.controllers.nr_plus`, :mod:`~nrd.controllers.px4`)."""
