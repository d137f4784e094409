"""``nrd doctor``: read-only checks of PX4's parameters, the link and the vehicle against nrd's config."""
