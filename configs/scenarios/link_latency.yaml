name: link_latency
description: 20 ms extra latency each way with 5 ms jitter.
expects: the companion keeps flying; its pose-to-command latency and tracking error grow.
outcome: mission_complete
link:
  uplink: {latency_s: 0.02, jitter_s: 0.005}
  downlink: {latency_s: 0.02, jitter_s: 0.005}
