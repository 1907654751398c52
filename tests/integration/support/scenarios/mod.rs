//! API scenarios that run on either store: each is a test of its own file
//! on SQLite (`None`) and part of `cluster::the_api_answers_the_same_on_postgresql`
//! on PostgreSQL (`Some(url)`).

pub mod dicomweb;
pub mod reports;
pub mod service;
