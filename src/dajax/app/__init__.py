"""What a command works on: the cell file a user writes, read into the parts the library takes."""
