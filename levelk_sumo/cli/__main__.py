from levelk_sumo.cli.app import main

raise SystemExit(main())
