name: rc_offboard_off
description: An RC transmitter is present; at t = 20 s the pilot turns the offboard switch (channel 5) off.
expects: the companion stops commanding at once and leaves PX4 in control (POSCTL).
outcome: guard_rc_override
rc: {present: true, offboard_switch_on: true}
events:
  - {t_s: 20.0, kind: rc_offboard_switch, switch_on: false}
