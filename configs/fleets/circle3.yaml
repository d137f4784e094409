# Three vehicles on one horizontal circle (the paper's circle_horizontal: radius 0.8 m, 1.25 m up, P = 3.14 s),
# 120 degrees apart (phases 0, 1/3, 2/3): the chord between neighbours is 0.8 * sqrt(3) = 1.39 m all the way round.
# Each vehicle powers up 1.0 m outside the circle on its own radius (origin_room_ned_m), so the take-offs and the
# landings run along separate radii.  Without connect: each flies its own built-in sitl_mock (nrd fleet fly / sim);
# for PX4 SITL instances 0, 1, 2 see circle3_px4.yaml.
name: circle3
trajectory: circle_horizontal
duration_s: 20.0
controller: nr
min_separation_m: 0.5       # the plan must keep every pair this far apart, take-off to landing
guard_separation_m: 0.3     # in flight: predicted closer than this -> the pair holds and lands, and so does the fleet
vehicles:
  - name: alpha
    config: sim
    target_system: 1
    origin_room_ned_m: [1.8, 0.0, 0.0]
    phase: 0.0
  - name: bravo
    config: sim
    target_system: 2
    origin_room_ned_m: [-0.9, 1.5588, 0.0]
    phase: 0.3333333333333333
  - name: charlie
    config: sim
    target_system: 3
    origin_room_ned_m: [-0.9, -1.5588, 0.0]
    phase: 0.6666666666666666
