"""``python -m train.benchmark``: the card (:func:`train.benchmark.main`)."""

from train.benchmark import main

if __name__ == "__main__":
    main()
