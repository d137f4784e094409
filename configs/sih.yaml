# PX4's own SITL with its SIH quadrotor X (airframe 10040_sihsim_quadx, the simulator of
# the PX4 recording in tests/data/px4_reference): 1.0 kg, thrust linear in the throttle, 4 x 5 N = 20 N.
# Start PX4 (make px4_sitl sihsim_quadx), then: nrd fly --config configs/sih.yaml --traj NAME.
# Every key is validated (nrd/app/config.py): an unknown key or a value out of range is
# an error naming this file, the key and the allowed range.  Units: SI, NED (z down).

# What flies.  The mass and the thrust fit are the paper's; the limits bound the
# trajectories the mission accepts (its preflight feasibility check): the VEHICLE's
# physical limits (PX4's own), not the controller's barrier limits.
vehicle:
  name: sih_quadx                # label in the summary
  mass_kg: 1.0                   # SIH_MASS
  # SIH: T = SIH_T_MAX (5 N) x sum of the 4 motor commands: F = 20 N x u; hover at u = 0.4903
  # (PX4 SIH recording: 0.4901)
  thrust_model: {name: linear, params: {max_force_n: 20.0}}
  max_speed_mps: 2.0             # trajectory speed limit (the paper's fastest, circle_horizontal: 1.6 m/s)
  max_acc_mps2: 9.8              # trajectory acceleration limit: g tan(45 deg), PX4's tilt limit
  max_tilt_deg: 45.0             # trajectory tilt limit: PX4 MPC_TILTMAX_AIR (45 deg)
  max_rate_radps: 3.84           # body angular speed |w|: PX4 MC_ROLLRATE_MAX 220 deg/s (the controller's own
                                 # +-0.8 rad/s barrier only warns: it saturates gracefully, as the paper's fast rows)

# The NR flow controller exactly as in the paper (nrd/control/nr_flow.py).
controller:
  predictor: linear              # linear (the paper's) | nonlinear
  horizon_s: 0.8                 # prediction horizon T
  alpha: [30.0, 30.0, 30.0, 30.0]  # NR speed-up per channel [thrust, p, q, r]
  gamma: 1.0                     # integral-CBF gain (effective alpha * gamma)
  rate_limit_radps: [0.8, 0.8, 0.8]  # |p|, |q|, |r| limits (paper Algorithm 1)
  # the authors' 0.5..27 N for their 1.69 kg vehicle scaled by the mass ratio 1.0 / 1.69
  # (0.296..15.98 N): the same thrust-to-weight band, 0.03..1.63 g; 16 N is 0.8 throttle
  thrust_min_n: 0.3              # collective thrust limits, N
  thrust_max_n: 16.0             # (0.8 throttle; SIH gives 20 N at full throttle)
  mass_kg: 1.0                   # mass in the predictor (SIH_MASS)
  gravity_mps2: 9.80665          # g of every prediction model (standard gravity; local g differs by < 0.3 %)
  rk4_step_s: 0.05               # RK4 step of the nonlinear predictor
  dt_max_s: 0.05                 # cap on the measured tick interval in the Euler step
  tilt_limit_deg: 0.0            # optional tilt barrier (0 = off, as in the paper)
  # the variants beyond the paper (nrd/control/nr_plus.py), all off: this section is the paper's
  # controller exactly.  Switch one on and fly `--controller nr-variants` (`nr` refuses them); `--controller nr-plus` uses nr_plus below.
  input_profile: false           # predict with the reference's own input profile (flatness) + feed-forward
  enhanced_feedforward: false    # add J^-1 (r'(t+T) - drho/dt) to the flow (the "enhanced" NR)
  lag_compensation: false        # actuator dead time + first-order lag in the prediction
  actuator_dead_s: [0.004, 0.038, 0.038, 0.038]  # [thrust, p, q, r], used with lag_compensation
  actuator_tau_s: [0.0125, 0.051, 0.051, 0.051]  # [thrust, p, q, r] (PX4 SIH recording: 38 ms + 51 ms)
  drag_n_per_mps: [0.0, 0.0, 0.0]  # linear drag [x, y, z] in the prediction (0 = none, as the paper)
  offset_ki_per_s: [0.0, 0.0, 0.0, 0.0]  # integral of the measured error [x, y, z, yaw] (0 = off)
  offset_limit_m: 0.5            # bound on the integral's target shift
  latency_compensation: false    # predict the pose forward to when the command reaches PX4
  latency_default_s: 0.0         # one-way link latency until TIMESYNC has measured it
  profile_limit: clip            # clip | scale: a reference input profile beyond the barrier box
  horizons_s: [0.0, 0.0, 0.0, 0.0]  # per-channel horizons [x, y, z, yaw] (0 = horizon_s)
  large_error_horizon_s: 0.0     # long horizon blended in on large errors (0 = off, as the paper; docs/stability.md)
  large_error_on: 0.5            # NR step / barrier-box room where the long horizon starts to blend in
  large_error_full: 1.0          # NR step / barrier-box room where it takes over fully
  large_error_release_s: 0.5     # time constant of the return to the base horizon
  mid_error_horizon_s: 0.0       # middle horizon between the base and the long one (0 = off)
  mid_error_on: 0.5              # base NR step / box room where the middle horizon starts to blend in
  mid_error_full: 1.0            # base NR step / box room where it takes over fully
  infeasible_horizon_s: 0.0      # horizon for a reference beyond the barrier box (0 = horizon_s)
  disturbance_observer_radps: 0.0  # acceleration-disturbance observer bandwidth (0 = off)
  disturbance_limit_mps2: 3.0    # bound on the estimated disturbance
  thrust_gain_radps: 0.0         # thrust-gain estimator bandwidth (mass / thrust-curve error; 0 = off)
  thrust_gain_limit: 0.3         # the estimated gain is kept within 1 +- this
  velocity_fusion_s: 0.0         # velocity corrected toward the position's derivative, time constant (0 = off)
  rate_lag_adapt_s: 0.0          # time constant of the in-flight estimate of the rate loop's roll/pitch lag (0 = off)
  drag_adapt_radps: 0.0          # bandwidth (at 1 m/s) of the estimator of the drag the model misses (0 = off)
  drag_adapt_limit_n_per_mps: 5.0  # the largest extra drag it may estimate, N/(m/s)

# --controller nr-plus: the NR flow with the variants beyond the paper (nrd/control/nr_plus.py,
# docs/benchmarks.md "Beyond the paper"), applied on top of `controller` (its mass and limits).  The
# recommended set for this vehicle.  The actuator numbers are dead time + first-order lag fits of
# PX4's inner loop (default gains) as sitl_mock runs it on sih_quadx: `nrd bench identify --vehicle sih_quadx`;
# the same fit on the PX4 SIH recording's
# gyro-filtered rate gives 38-39 ms + 51 ms (the true rate leads it by ~5 ms).
nr_plus:
  predictor: nonlinear           # RK4 of the point-mass-with-attitude model, exact Jacobian
  horizon_s: 0.3                 # T, re-derived on real PX4 SITL (issue #24): 0.3 s flies the five paper rows at
                                 # 0.010-0.013 m (0.6 s: 0.028-0.064); its delay margin on PX4's real loops is
                                 # 20-28 ms of unmodelled delay (docs/stability.md section 7; 0.4 s: 51 ms)
  infeasible_horizon_s: 0.8      # a reference beyond the barrier box flies with the paper's T (0.3 s diverges there)
  alpha: [30.0, 30.0, 30.0, 30.0]  # NR speed-up per channel, as the paper
  gamma: 1.0                     # integral-CBF gain, as the paper
  rk4_step_s: 0.2                # RK4 steps of at most 0.2 s (0.1 s gives the same RMSE, twice the cost)
  input_profile: true            # predict with the reference's own thrust/rate profile (flatness) + feed-forward
  enhanced_feedforward: false    # the "enhanced" NR feed-forward J^-1 (r'(t+T) - drho/dt): measured, not better
  lag_compensation: true         # dead time + first-order lag of PX4's rate loop and the motors in the prediction
  actuator_dead_s: [0.0075, 0.0425, 0.0425, 0.115]  # [thrust, p, q, r]: PX4's own loops fitted on real PX4 SITL
  actuator_tau_s: [0.044, 0.038, 0.038, 0.328]      # (.ulg of 5 nr-plus flights; stability_sim.PX4_SITL_LAG)
  drag_n_per_mps: [1.0, 1.0, 1.0]  # SIH_KDV (body drag, N/(m/s))
  offset_ki_per_s: [0.5, 0.5, 0.5, 0.0]  # integral of the measured error [x, y, z, yaw] (1.0 is worse, 2.0 unstable)
  offset_limit_m: 0.5            # the integral's target shift is kept within +-0.5 m (its own barrier)
  disturbance_observer_radps: 2.0  # acceleration-disturbance observer (nrd/control/disturbance.py), shared by every
                                 # rung of the ladder: a steady 3 m/s wind on real PX4 SITL 0.555 m -> 0.009-0.013
                                 # m (the long rung latched with the integral frozen); nominal within 5 %
  disturbance_limit_mps2: 3.0    # bound on its estimate
  thrust_gain_radps: 1.0         # thrust-gain estimator (nrd/control/thrust_gain.py, vertical; z's observer then
                                 # off), re-derived on real PX4 SITL beside rate_lag_adapt_s: SIH_MASS 1.15 + MC_ROLL/
                                 # PITCHRATE_K 0.6, nrd not told, five rows 0.013-0.131 -> 0.009-0.013 m (with the
                                 # two below); nominal and wind unchanged (docs/stability.md sections 8-10, docs/px4.md)
  rate_lag_adapt_s: 3.0          # the rate loop's roll/pitch tau learnt in flight from ODOMETRY's rates
                                 # (nrd/control/rate_lag.py): actuator_tau_s's p, q are where it starts
  thrust_gain_limit: 0.3         # the estimated gain within 1 +- 0.3
  velocity_fusion_s: 0.0         # EKF2's velocity toward its position's derivative (EKF2 on SIH disagrees by 1-2
                                 # cm/s), off: 1.0 s measured no better on real PX4 (horizontal circle 0.014 m)
  drag_adapt_radps: 2.0          # the drag the model misses, estimated with the disturbance observer on one
                                 # innovation (nrd/control/disturbance.py; two separate estimators had fought: SIH_KDV 3
                                 # 0.106 m, with wind aborted); real PX4 SITL, SIH_KDV 3, horizontal circle at the
                                 # vehicle's rate limits 0.219 -> 0.020 m; nominal and wind within run-to-run spread
  drag_adapt_limit_n_per_mps: 5.0  # the largest extra drag it may estimate, N/(m/s)
  latency_compensation: true     # predict the pose forward to when the command reaches PX4 (TIMESYNC)
  latency_default_s: 0.0         # one-way link latency until TIMESYNC has measured it
  profile_limit: scale           # a reference input beyond the barrier box: scale the profile into it (clip: 2x worse)
  horizons_s: [0.0, 0.0, 0.0, 0.0]  # per-channel horizons [x, y, z, yaw]; 0 = horizon_s
  large_error_horizon_s: 1.15    # blend in a long flow while the NR step leaves the barrier box: the time the
                                 # rate box needs to level the largest tilt, acos(m g / thrust_max_n) / rate limit
                                 # (1.14 s here; nrd.control.stopping.untilt_time_s; docs/stability.md)
  large_error_on: 0.5            # NR step / barrier-box room where the long flow starts to blend in
  large_error_full: 1.0          # NR step / barrier-box room where it takes over fully
  large_error_release_s: 0.5     # time constant of the return to horizon_s once the error has settled
  mid_error_horizon_s: 0.6       # a middle rung: the 0.3 s flow's linear region is only 17 mm (|J| q_max), so a
                                 # push, a step or an un-ramped start blends first into 0.6 s (0.2 m), then 1.15 s
  mid_error_on: 2.0              # base NR step / box room where 0.6 s starts to blend in (~50 mm of error: at 0.5
                                 # the blend fired on the horizontal circle's own 20 mm and froze the integral,
                                 # real PX4: 0.050 m; at 2.0: 0.012 m)
  mid_error_full: 4.0            # where it takes over fully; the 0.6 s rung blends into 1.15 s at large_error_on/full

# The control loop: one task, fixed rate, absolute deadlines.
loop:
  rate_hz: 100.0                 # paper: 100 Hz (allowed 10..500)
  schedule: deadline             # deadline: fixed rate on absolute deadlines | pose: a tick per new pose (lowest latency)
  controller: nr                 # nr (the paper's) | nr-plus (nr_plus below) | nr-variants | px4 | px4-ff (nrd.controllers.registry)

# The safety guard, checked every tick independently of the controller (nrd/flight/guard.py).
guard:
  pose_timeout_s: 0.1            # pose older than this -> PX4 holds (AUTO.LOITER), then lands
  min_pose_rate_hz: 20.0         # pose arriving slower than this -> the same
  geofence_min_ned_m: [-3.0, -3.0, -3.0]  # box corner, NED: 3 m up at most
  geofence_max_ned_m: [3.0, 3.0, 0.3]     # box corner, NED: 0.3 m below the origin (the ground)
  max_tracking_error_m: 1.0      # |p - r(t)| above this -> abort and land
  max_clock_stall_s: 1.0         # a stall of PX4's clock longer than this -> PX4 holds, then lands; shorter
                                 # ones the reference waits out (nrd/flight/clock_hold.py: lockstep SITL)
  max_command_gap_s: 0.25        # last setpoint sent older than this -> abort and land (PX4 COM_OF_LOSS_T is 1 s)
  min_rate_fraction: 0.5         # setpoints sent per rate_window_s below this fraction of loop.rate_hz -> abort and land
  rate_window_s: 1.0             # window of that achieved-rate check (late ticks alone never abort: nrd.flight.guard)
  mode_lost_heartbeats: 2        # HEARTBEATs >= 0.5 s apart of an armed non-OFFBOARD mode, held 1.1 s: nrd stops commanding
  heartbeat_timeout_s: 3.0       # autopilot HEARTBEAT (1 Hz) older than this -> exit safely
  battery_low_pct: 20.0          # remaining charge below this -> return to the start and land
  rc_offboard_channel: 5         # RC channel of the offboard switch (1-based)
  rc_switch_threshold_us: 1500.0  # switch channel below this = offboard off: stop commanding, PX4 in control
  rc_required: false             # true: refuse to fly (and abort) without a live RC link
  rc_timeout_s: 0.5              # RC_CHANNELS older than this = no RC
  rc_override_hold_s: 0.3        # the switch must read off this long (>= 3 RC_CHANNELS, none on) before nrd lets go
  max_command_rate_radps: 1.0    # a body-rate command beyond this is never sent (controller limit 0.8 + margin)
  min_command_throttle: 0.0      # a normalized thrust below this is never sent

# The mission: stream -> OFFBOARD -> arm -> take off -> settle -> track -> return -> land.
mission:
  stream_before_offboard_s: 1.0  # setpoints streamed before the OFFBOARD switch (PX4 docs: >= 1 s)
  start_ned_m: [0.0, 0.0, 0.0]   # where the vehicle stands before take-off (PX4's local origin)
  takeoff_height_m: 1.0          # height above the start the take-off reaches (must be inside the geofence)
  takeoff_duration_s: 4.0        # climb to the trajectory's start
  settle_s: 2.0                  # hold at the start before tracking
  transient_s: 5.0               # first seconds of tracking cut from the RMSE
  return_duration_s: 4.0         # flight back to the start after tracking
  return_to: start              # start: fly back to the start point; path: slow to rest along the trajectory (a fleet's default)
  land_timeout_s: 30.0           # NAV_LAND to landed and disarmed, else the mission fails
  autopilot_wait_s: 15.0         # no autopilot HEARTBEAT this long: refuse, saying what was heard
  pose_wait_s: 10.0              # autopilot heard, no usable pose this long: refuse, saying why
  default_duration_s: 20.0       # tracking time when --duration is not given
  takeover: false                # true (or --takeover): fly a vehicle found armed / in the air, from a hold
                                 # where it is; false: refuse it, send nothing

# The MAVLink link.
link:
  connect: udpin:0.0.0.0:14540   # PX4 SITL's offboard-API link sends from UDP 14580 to 14540
  stream_rates_hz:               # requested with SET_MESSAGE_INTERVAL (MAV_CMD 511), Hz
    ODOMETRY: 100.0              # the pose, at the loop rate
    ATTITUDE_QUATERNION: 50.0    # pose fallback if ODOMETRY is refused (PX4 default 50)
    LOCAL_POSITION_NED: 30.0     # pose fallback (PX4 default 30)
    EXTENDED_SYS_STATE: 5.0      # landed state (PX4 default 5)
    SYS_STATUS: 5.0              # battery (PX4 default 5)
    BATTERY_STATUS: 1.0          # battery detail (PX4 default 0.5)
    RC_CHANNELS: 20.0            # the offboard switch (PX4 default 20)
    ATTITUDE: 0.0                # off (PX4 default 100 Hz): ODOMETRY carries the attitude; saves link and CPU
    HIGHRES_IMU: 0.0             # off (PX4 default 50 Hz): not used
    GLOBAL_POSITION_INT: 0.0     # off (PX4 default 50 Hz): not used indoors
    ALTITUDE: 0.0                # off (PX4 default 10 Hz): not used (ODOMETRY carries the height)
    VFR_HUD: 0.0                 # off (PX4 default 10 Hz): not used
    ATTITUDE_TARGET: 0.0         # off (PX4 default 10 Hz): PX4's echo of our setpoint, not used
    POSITION_TARGET_LOCAL_NED: 0.0  # off (PX4 default 10 Hz): not used
  heartbeat_hz: 1.0              # our HEARTBEAT (MAV_TYPE_ONBOARD_CONTROLLER), >= 1 Hz
  timesync_hz: 10.0              # TIMESYNC requests (0 = off)
  command_timeout_s: 0.5         # COMMAND_ACK wait before a re-send
  command_retries: 3             # re-sends of an unacknowledged command
  signing_key_file: null         # MAVLink 2 signing key (nrd keygen; mode 0600); null = unsigned
  target_system: null            # pin PX4's MAV_SYS_ID (1..255); null = the first PX4 HEARTBEAT (logged)
  target_component: null         # pin its component (1 = autopilot); null = that system's autopilot

# sitl_mock, for `nrd sim --config sih` (the same vehicle in the mock).
sim:
  vehicle: sih_quadx             # configs/vehicles/NAME.yaml or a path
  scenario: null                 # configs/scenarios names (comma-separated) or paths; null = nominal
  physics_rate_hz: 500.0         # physics and PX4 rate-loop rate (250..1000)
  seed: null                     # random seed; null = the scenario's
  mock_batch: true               # the embedded mock as SCHED_BATCH: it never preempts nrd (PX4 has its own processor)

# Where the pose comes from (nrd/pose): the authoritative source; the controller and the guard use
# only its poses (another attached source's are kept apart, e.g. to compare mocap with PX4).
pose:
  source: px4                    # px4: PX4's ODOMETRY; natnet (OptiTrack Motive), qtm (Qualisys), vicon: motion capture
  address: null                  # mocap server HOST[:PORT] (natnet 1510, qtm 22223, vicon 801); null: the embedded mock's
  body: nrd_quad                 # rigid-body (subject) name in the mocap software; natnet also takes its id
  frame: null                    # the mocap's world frame y-up | z-up; null: the protocol's (natnet y-up, qtm/vicon z-up)
  control: mocap                 # with a mocap source, fly on: mocap (lowest latency) | px4 (PX4's fused estimate)
  velocity: px4                  # mocap velocity: px4 (PX4's EKF, fusing the relay) | filter (line fit)
  velocity_window_s: 0.05        # velocity filter window, s (its lag ~ half of it, in the latency budget)
  relay: true                    # send the mocap pose to PX4 as vision (ODOMETRY, estimator VISION) for EKF2
  relay_message: odometry        # odometry | vision_position_estimate
  relay_rate_hz: 50.0            # most vision messages per second to PX4 (PX4 docs: 30-50 Hz or more)
  relay_pos_std_m: 0.01          # position standard deviation sent in the covariance, m
  relay_att_std_rad: 0.02        # attitude standard deviation sent in the covariance, rad
  min_rate_hz: 50.0              # mocap frame-rate band: the preflight refuses outside it, flight warns
  max_rate_hz: 1000.0            # (the guard's min_pose_rate_hz / pose_timeout_s still end a starved stream)
  max_divergence_m: 0.3          # mocap vs PX4's estimate: beyond it for divergence_time_s, PX4 holds and lands
  divergence_time_s: 0.5         # how long the divergence may last, s
  self_test: true                # frame self-test before arming: mocap vs PX4 attitude (nrd.pose.selftest)
  tilt_tol_deg: 10.0             # self-test: roll/pitch agreement, deg
  yaw_tol_deg: 15.0              # self-test: heading agreement (only when PX4 keeps its own heading), deg
  processing_latency_s: 0.0      # capture-to-transmit latency of a source without a report (QTM, Vicon), s
  connect_timeout_s: 3.0         # wait for the mocap server to answer, s
  first_frame_timeout_s: 3.0     # wait for the body's first frame, s
  local_address: 127.0.0.1       # natnet: this computer's address on the mocap network
  multicast: false               # natnet: multicast (Motive's default) instead of unicast

# nrd serve (nrd/service): the long-running service.  Missions start on the RC offboard switch's rising edge
# (guard.rc_offboard_channel / rc_switch_threshold_us) or on `nrd ctl start`; with neither, it never arms.
service:
  rc_start: true                 # start the mission below when the pilot flips the offboard switch on (an edge)
  rc_start_unsigned_udp: false   # ...also over an unsigned UDP link (anyone there can send RC_CHANNELS): refused
                                 # at start-up unless true (nrd ctl status says so); serial and signed links need nothing
  rc_debounce_s: 0.2             # the switch must read on (or off) this long, s
  rc_hysteresis_us: 50.0         # on: >= threshold + this; off: < threshold - this, us
  traj: lemniscate               # the RC-switch mission: trajectory,
  controller: null               #   controller (null: loop.controller),
  duration_s: null               #   tracking time (null: mission.default_duration_s),
  period_s: null                 #   trajectory period (null: the trajectory's own)
  control_socket: null           # null: $RUNTIME_DIRECTORY/ctl.sock (systemd), else nrd's runtime directory; 0660
  idle_rate_hz: 20.0             # the service loop between missions (link, RC switch, watchdog), Hz
  keep_runs: 200                 # run directories kept under the log root (oldest deleted first)
  max_log_mb: 4000.0             # and at most this much of them, MB
  min_free_mb: 200.0             # a mission is refused below this much free space on the log root, MB

# nrd identify (nrd/identify): the identification flight after take-off at the hover point, then its fits.
identify:
  controller: nr                 # holds the hover and flies the legs between excitations (the paper's: no lag model)
  hover_s: 3.0                   # steady hover first: the hover throttle, s
  rate_amp_radps: [0.6, 0.6, 0.8]  # rate-pulse amplitude [p, q, r], rad/s (+amp, then -amp, per axis)
  pulse_s: 0.25                  # each rate pulse, s
  recover_s: 1.5                 # hover control after each pulse or step, s
  thrust_step: 0.05              # collective-throttle step (PX4 normalized thrust), + then -
  thrust_step_s: 0.3             # each throttle step, s
  leg_speed_mps: 1.0             # constant-velocity legs along x and y (drag), m/s
  leg_length_m: 2.5              # out and back, m (0: no legs, no drag fit); checked against the geofence
  min_r2: 0.8                    # a lag fit below this R^2 is not used: the base config's numbers stay
  max_rel_ci: 0.5                # a number whose 95 % interval is wider than this fraction of it: the same

# When the flight log cannot be written (disk full, I/O error, read-only; nrd/records/log_settings.py): the
# log goes on degraded, never stopping the flight, and summary.json says so (log_degraded, bytes lost).
log:
  on_write_error: continue       # continue (the mission flies on) | land (hold, land, disarm at once)
