name: mass_mismatch
description: The real vehicle is 10 % heavier than its model (payload).
expects: the companion flies; the paper-faithful controller shows a steady hover offset of about (T^2/2) g 0.1 ~ 0.31 m.
outcome: mission_complete
vehicle: {mass_scale: 1.10}
