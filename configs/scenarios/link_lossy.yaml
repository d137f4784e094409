name: link_lossy
description: >
  A poor telemetry link in both directions - 5 % loss, 1 % duplicates,
  1 % reordered within 30 ms, 1 % frames preceded by garbage bytes, 0.5 % corrupted.
expects: the companion counts drops and bad CRCs and keeps flying (offboard signal stays fresh).
outcome: mission_complete
link:
  uplink: {latency_s: 0.005, jitter_s: 0.002, loss: 0.05, duplicate: 0.01, reorder: 0.01, reorder_window_s: 0.03, garbage: 0.01, corrupt: 0.005}
  downlink: {latency_s: 0.005, jitter_s: 0.002, loss: 0.05, duplicate: 0.01, reorder: 0.01, reorder_window_s: 0.03, garbage: 0.01, corrupt: 0.005}
