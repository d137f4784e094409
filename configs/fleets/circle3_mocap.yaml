# circle3 under one motion-capture system (OptiTrack NatNet): every vehicle a rigid body of one stream, PX4 fusing
# it as external vision, so every local frame IS the room frame (origin_room_ned_m [0, 0, 0]) and each vehicle
# stands at its own ground point.  Without connect: one built-in sitl_mock flies all three and is the mocap system
# too (one NatNet server streaming nrd_quad_1..3).  For a real lab: give each vehicle its connect and pose.address.
name: circle3_mocap
trajectory: circle_horizontal
duration_s: 20.0
controller: nr
min_separation_m: 0.5
guard_separation_m: 0.3
vehicles:
  - name: alpha
    config: sim
    target_system: 1
    ground_room_ned_m: [1.8, 0.0, 0.0]
    phase: 0.0
    overrides: {pose: {source: natnet, body: nrd_quad_1}}
  - name: bravo
    config: sim
    target_system: 2
    ground_room_ned_m: [-0.9, 1.5588, 0.0]
    phase: 0.3333333333333333
    overrides: {pose: {source: natnet, body: nrd_quad_2}}
  - name: charlie
    config: sim
    target_system: 3
    ground_room_ned_m: [-0.9, -1.5588, 0.0]
    phase: 0.6666666666666666
    overrides: {pose: {source: natnet, body: nrd_quad_3}}
