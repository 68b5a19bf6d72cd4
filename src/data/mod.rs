pub mod batch;
pub mod inspect;
pub mod pose;
pub mod schema;
pub mod shard;
pub mod window;
