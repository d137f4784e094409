# crossing3 on three real PX4 SITL instances (see circle3_px4.yaml for how to start them), each on configs/sih.yaml.
# Three vehicles on one figure-eight (lemniscate_horizontal at scale 2: 1.4 m x 1.4 m, 1.25 m up, P = 6.28 s), a
# third of a period apart: every vehicle crosses the centre, each 2.1 s after the one before, and the closest two come
# is 0.80 m (the plan's own figure: nrd fleet plan --fleet crossing3).  Each powers up 1.0 m beyond its start point.
name: crossing3_px4
trajectory: lemniscate_horizontal
scale: 2.0
duration_s: 20.0
controller: nr
min_separation_m: 0.5
guard_separation_m: 0.3
vehicles:
  - name: alpha
    config: sih
    connect: udpin:127.0.0.1:14540
    target_system: 1
    origin_room_ned_m: [1.2, 1.2, 0.0]
    phase: 0.0
  - name: bravo
    config: sih
    connect: udpin:127.0.0.1:14541
    target_system: 2
    origin_room_ned_m: [-1.4, 1.4, 0.0]
    phase: 0.3333333333333333
  - name: charlie
    config: sih
    connect: udpin:127.0.0.1:14542
    target_system: 3
    origin_room_ned_m: [1.4, -1.4, 0.0]
    phase: 0.6666666666666666
