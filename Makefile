# The two commands a newcomer needs (see README.md).
.PHONY: demo test

demo:
	bash scripts/run.sh

test:
	bash scripts/test.sh
