name: realistic
description: >
  The default conditions for benchmarks - motion-capture-grade pose noise
  (2 mm, 0.2 deg), estimator output 5 ms old, 10-20 ms companion link latency
  (7.5 ms +- 1.5 ms each way), light wind (0.5 m/s mean, 0.3 m/s gusts).
expects: a correct companion flies its mission, lands and disarms.
outcome: mission_complete
estimator:
  pos_noise_std_m: [0.002, 0.002, 0.002]
  vel_noise_std_mps: [0.01, 0.01, 0.01]
  att_noise_std_rad: [0.0035, 0.0035, 0.0035]
  rate_noise_std_radps: [0.01, 0.01, 0.01]
  delay_s: 0.005
wind: {mean_ned_mps: [0.5, 0.0, 0.0], gust_sigma_mps: [0.3, 0.3, 0.1], gust_tau_s: [2.0, 2.0, 2.0]}
link:
  uplink: {latency_s: 0.0075, jitter_s: 0.0015}
  downlink: {latency_s: 0.0075, jitter_s: 0.0015}
