# Tests: nrd doctor counts the autopilot's MAVLink sequence-number gaps (nrd.doctor.checks.message_loss).
name: doctor_lossy_link
description: >
  A bad telemetry link - 15 % of the autopilot's frames lost (5 % of ours), with link_lossy's latency,
  jitter and reordering.
expects: nrd doctor fails message-loss (above 10 %); PARAM_REQUEST_READ re-asked until answered.
outcome: mission_complete
link:
  uplink: {latency_s: 0.005, jitter_s: 0.002, loss: 0.05, reorder: 0.01, reorder_window_s: 0.03}
  downlink: {latency_s: 0.005, jitter_s: 0.002, loss: 0.15, reorder: 0.01, reorder_window_s: 0.03}
