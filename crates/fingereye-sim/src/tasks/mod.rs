//! The three simulation tasks of the paper: coin standing, nut picking, peg-in-hole pushing.

pub mod coin;
pub mod nut;
pub mod peg;

/// The task called `name` on the command line.
pub fn by_name(name: &str) -> Option<Box<dyn crate::Task>> {
    match name {
        "coin" => Some(Box::new(coin::CoinTask::default())),
        "nut" => Some(Box::new(nut::NutTask::default())),
        "peg" => Some(Box::new(peg::PegTask::default())),
        _ => None,
    }
}

/// Task names accepted by [`by_name`].
pub const NAMES: [&str; 3] = ["coin", "nut", "peg"];
