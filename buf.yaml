# buf configuration of the public API (proto/). Run with scripts/buf-lint.sh.
version: v2
modules:
  - path: proto
lint:
  use:
    - STANDARD
    - COMMENTS
  ignore:
    # Vendored googleapis definitions keep their upstream names.
    - proto/google
breaking:
  use:
    - FILE
