//! grasp-io
