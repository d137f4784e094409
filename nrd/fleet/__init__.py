"""The fleet: several vehicles flying one formation in one room frame (``nrd fleet``).

* :mod:`nrd.fleet.config` -- the fleet file (configs/fleets/*.yaml), validated;
* :mod:`nrd.fleet.formation` -- each vehicle's trajectory in its local frame, the plan over the room;
* :mod:`nrd.fleet.plan` -- the planned separation over the whole mission (refused before anything arms);
* :mod:`nrd.fleet.separation` -- the live separation prediction (closest approach over a horizon);
* :mod:`nrd.fleet.coordinator` -- gates, the shared start, the separation guard, one abort for all;
* :mod:`nrd.fleet.runner` -- the shell: N daemons on one event loop and one clock (lockstep or real time);
* :mod:`nrd.fleet.cli` -- ``nrd fleet fly | sim | plan``.
"""
