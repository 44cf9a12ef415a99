import sys

from splatr_pipeline.cli import main

sys.exit(main())
