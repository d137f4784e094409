# Tests: nrd doctor reads RC_MAP_OFFB_SW when RC is present (nrd.doctor.checks.rc_offboard_switch).
name: doctor_rc_switch_unmapped
description: An RC transmitter is present but PX4 has no offboard switch mapped (RC_MAP_OFFB_SW 0, its default).
expects: nrd doctor warns rc-offboard-switch (only nrd's guard watches the switch); a mission still flies.
outcome: mission_complete
rc: {present: true, offboard_switch_on: true}
px4:
  rc_map_offb_sw: 0
