from idmpc.cli import main

raise SystemExit(main())
