import sys

from sb3_frpo.cli import main

sys.exit(main())
