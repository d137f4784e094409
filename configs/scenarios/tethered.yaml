name: tethered
description: "Power from a tether (a 100 Ah pack at 4S): the battery never runs low. For soak runs, which test the software over an hour, not the airframe's endurance (a 5 Ah pack lasts ~18 min of hover here)."
expects: "nothing unusual: a correct companion flies its mission for as long as it is told to"
battery: {capacity_ah: 100.0}
