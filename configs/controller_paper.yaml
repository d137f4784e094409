# The paper-faithful NR flow controller (Morales-Cuadrado et al., ACC 2024):
# linear predictor, alpha 30 on every channel, T = 0.8 s, I-CBF gamma 1,
# body rates within +-0.8 rad/s (Algorithm 1); thrust limits from the authors' code
# for the 1.69 kg Holybro x500 v2.  Every key is validated (nrd.control.nr_flow.NRConfig).
controller:
  predictor: linear        # linear | nonlinear
  horizon_s: 0.8
  alpha: [30.0, 30.0, 30.0, 30.0]   # [thrust, p, q, r]
  gamma: 1.0
  rate_limit_radps: [0.8, 0.8, 0.8]
  thrust_min_n: 0.5
  thrust_max_n: 27.0
  mass_kg: 1.69
  rk4_step_s: 0.05
  dt_max_s: 0.05
  tilt_limit_deg: 0.0      # 0 = no tilt barrier
