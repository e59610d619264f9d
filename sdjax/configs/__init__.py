"""The shipped training configs (``sdjax train --config NAME``); each file defines ``config``."""
