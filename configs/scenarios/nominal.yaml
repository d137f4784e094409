name: nominal
description: Perfect conditions - truth-valued estimator, ideal link, no wind.
expects: a correct companion flies its mission, lands and disarms.
outcome: mission_complete
