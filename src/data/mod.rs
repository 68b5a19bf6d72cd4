pub mod pose;
pub mod schema;
pub mod shard;
