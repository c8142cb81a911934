//! grasp-engine
