pub use tlqg_ad as ad;
