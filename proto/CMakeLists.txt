# placeholder: haustra.v1 proto (issue 4)
