//! `orthonav`: the command line.

fn main() {
    println!("orthonav");
}
