# circle3 on three real PX4 SITL instances side by side (../shared/px4-sitl/start RUN --instance N: system id N + 1,
# offboard link 14580 + N -> 127.0.0.1:14540 + N), each on configs/sih.yaml (PX4's SIH quadrotor, 1 kg).
#   for n in 0 1 2; do ../shared/px4-sitl/start /tmp/px4-$n --instance $n; done
#   nrd fleet fly --fleet circle3_px4
#   for n in 0 1 2; do ../shared/px4-sitl/stop /tmp/px4-$n; done
# The SIH instances fly in separate simulated worlds; the room frame (origin_room_ned_m) is where they would stand.
name: circle3_px4
trajectory: circle_horizontal
duration_s: 20.0
controller: nr
min_separation_m: 0.5
guard_separation_m: 0.3
vehicles:
  - name: alpha
    config: sih
    connect: udpin:127.0.0.1:14540
    target_system: 1
    origin_room_ned_m: [1.8, 0.0, 0.0]
    phase: 0.0
  - name: bravo
    config: sih
    connect: udpin:127.0.0.1:14541
    target_system: 2
    origin_room_ned_m: [-0.9, 1.5588, 0.0]
    phase: 0.3333333333333333
  - name: charlie
    config: sih
    connect: udpin:127.0.0.1:14542
    target_system: 3
    origin_room_ned_m: [-0.9, -1.5588, 0.0]
    phase: 0.6666666666666666
