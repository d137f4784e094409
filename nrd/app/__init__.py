"""The application shell: config loading (``config``), runners that wire a daemon to a
link and a clock (``runner``), and the kill switch (``killswitch``)."""
