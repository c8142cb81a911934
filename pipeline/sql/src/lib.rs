//! grasp-sql
