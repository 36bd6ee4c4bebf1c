# browser tests
