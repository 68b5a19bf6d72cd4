//! Data generation (docs/data.md, "The simulator"): a damaged-vehicle simulator on rapier3d, the random-walk
//! driver, and damage descriptions.
pub mod car;
pub mod damage;
pub mod describe;
pub mod driver;
pub mod generate;
pub mod trial;
pub mod vehicle;

#[cfg(test)]
mod onset_tests;
#[cfg(test)]
mod sanity_tests;
