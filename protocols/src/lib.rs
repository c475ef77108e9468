//! biax-protocols: the test-protocol language and its executor (filled by the protocols issue).
