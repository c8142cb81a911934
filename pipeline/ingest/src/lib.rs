//! grasp-ingest
