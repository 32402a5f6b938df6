//! Learners for rmc (A2C, ICM, gradient monitoring, curriculum).
