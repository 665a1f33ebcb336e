//! Test support shared by the integration test files.

pub mod mock_llm;
