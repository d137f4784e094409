# Tests: nrd doctor / nrd fly's preflight read battery_remaining (SYS_STATUS) before a flight.
name: doctor_battery_low
description: The battery starts at 25 % state of charge, below guard.battery_low_pct (20 %) + 10.
expects: nrd doctor fails battery; nrd fly refuses before arming.
outcome: preflight_refused
battery: {initial_soc: 0.25}
