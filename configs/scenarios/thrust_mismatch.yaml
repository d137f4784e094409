name: thrust_mismatch
description: The rotors give 8 % less thrust than the thrust curve says (worn props, low battery).
expects: the companion flies with a steady altitude offset.
outcome: mission_complete
vehicle: {thrust_scale: 0.92}
