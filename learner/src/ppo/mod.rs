pub mod loss;
pub mod math;
