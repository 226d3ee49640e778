import sys

from kuatro.cli import main

sys.exit(main())
