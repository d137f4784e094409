name: wind_gusts
description: 2 m/s mean wind from the north with 0.8 m/s gusts.
expects: the companion keeps tracking (a steady offset with the paper-faithful controller).
outcome: mission_complete
wind: {mean_ned_mps: [-2.0, 0.0, 0.0], gust_sigma_mps: [0.8, 0.8, 0.3], gust_tau_s: [2.0, 2.0, 2.0]}
