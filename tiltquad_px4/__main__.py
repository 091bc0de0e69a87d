import sys

from tiltquad_px4.cli import main

sys.exit(main())
