name: battery_low
description: The battery drops to 12 % state of charge at t = 20 s.
expects: the companion returns to the start and lands.
outcome: guard_battery_low
events:
  - {t_s: 20.0, kind: battery_soc, soc: 0.12}
